"""model_node: the backward energy model online (streaming path of bev_energy_model.core).

For every DriveSample it runs wheel -> gearbox -> motor -> battery over the interval since the
previous sample and publishes the powertrain state, a sensor_msgs/BatteryState for the model
battery and the cumulative energy totals, all stamped with the input sample's time.

Online calibration (``calibration``, core.calibration.OnlineCalibration): when the measured pack
arrives on ``pack/battery_state`` (a bag from ``bev import-tum`` has it on ``battery/state``;
``bev replay`` remaps it), the load calibrator learns the drive's road load and unlogged aux draw
from the measured V*I against the preset model's own rows, each matched to the measurement at its
stamp (rows wait for the measurement stream to reach them: the pairs do not depend on callback
order; between two measurements the power is interpolated).  Every closed window (10 s of
measured samples) is published on ``model_calibration``, stamped with its last sample.
``calibration: apply`` (default): powertrain_state, model/battery_state and energy_totals are the
calibrated chain's (the same backward model with the corrected parameter set, its state kept
across the updates), once a first estimate applies (``calibration_delay_s`` after its window;
before it, and without measurements, they equal the open loop); the open loop's battery (the
preset's current, voltage and SOC: what an engineer compares with the measured pack) stays on
``model/open_loop/battery_state``.  ``estimate``: the estimate is published, the outputs stay open
loop - the choice when this node's own power drives a simulated pack (``bev run``: applying it
there would feed the estimate back into its own measurement).  ``off``: no estimator, no
subscription.  A reset, a time jump or a vehicle change resets the estimator too.

Topics
  drive_sample          bev_msgs/DriveSample       in   reliable, keep-last qos_depth
  pack/battery_state    sensor_msgs/BatteryState   in   measured V, I (I < 0 discharging); not with
                                                        calibration off
  powertrain_state      bev_msgs/PowertrainState   out  reliable, keep-last qos_depth
  model/battery_state   sensor_msgs/BatteryState   out  model battery (current < 0 discharging,
                                                        percentage 0..1; temperature NaN = not
                                                        modelled)
  energy_totals         bev_msgs/EnergyTotals      out  every totals_every_n samples
  model_calibration     bev_msgs/ModelCalibration  out  per closed window (calibration not off)
  model/open_loop/battery_state  sensor_msgs/BatteryState  out  the preset's battery (calibration
                                                        apply)
Service
  ~/reset               std_srvs/Trigger           model back to soc0, totals to zero, estimator
                                                   to its prior

Input rules (a rejected sample is counted by reason, logged (throttled) and not published): the
rules of ``core/inputs.py``, the same the cycle loader and ``simulate`` apply, with this node's
``max_speed_mps`` / ``max_grade_rad`` / ``max_accel_mps2`` (defaults: core.inputs.DEFAULT_LIMITS):
non-finite speed / grade / aux power, negative speed, speed above max_speed_mps, |grade| above
max_grade_rad, aux power < 0 or above 100 kW, an implied acceleration above max_accel_mps2, a
duplicate or slightly earlier stamp, a step shorter than 1 us.

Time base: a stamp more than ``time_jump_reset_s`` earlier than the last one (a bag looped, sim
time restarted) resets the model cleanly (SOC back to soc0, totals to zero) and says so (a
warning in the log, ``resets`` / ``last_reset`` in /diagnostics; the state after it has dt_s =
0).  A stamp more than ``max_gap_s`` (default 60 s, core.inputs.MAX_GAP_S) after the last one is
a time-base restart too: the gap is not integrated (nobody knows what the vehicle did in it: a
stamp jumping forward 10^6 s must not add 10,000 km), the state (SOC, totals) is kept, the
sample after it is a start row (dt_s = 0, which the pack simulator follows), and the node says
so (a warning, ``time_base_restarts`` / ``last_time_base_restart`` in /diagnostics; the totals'
``duration_s`` leaves the gap out).  A shorter gap (missing samples) is one step over the whole
interval: the energy is integrated over it with the mean speed of its two ends (exact for
constant speed or constant acceleration), the acceleration check uses the whole interval.

Counts (read by the in-process pipeline's summary): ``received`` = ``accepted`` + ``rejected``
(by reason in ``counters``) + ``failed`` (a callback exception); ``resets`` with the totals of
each finished segment in ``segments`` (why it ended, distance, battery energy, duration).

Diagnostics (/diagnostics, see nodes/diagnostics.py): rates of drive_sample in and
powertrain_state out, rejections by reason (core.inputs.REASONS: non_finite, negative_speed,
speed_too_high, grade_too_large, negative_aux_power, aux_power_too_high, accel_too_large,
stamp_not_increasing, dt_too_small; and non_finite_output), ``limits_last_period`` (the
PowertrainState LIMIT_* bits seen since the last report, by their core names:
bev_energy_model.core.model.LIMITS), ``resets``, ``last_reset``, ``time_base_restarts``,
``last_time_base_restart``, ``soc``; with the calibration: ``calibration_windows``, the factors
and the unlogged draw now, measurements ``matched`` / ``unmatched`` to samples,
``measurement_out_of_order`` (dropped), ``measurement_late`` (after its samples went on without
it), ``calibration_behind`` (samples that may have used an older estimate: the measurements lag
by more than calibration_delay_s).  Levels by the diag_* parameters.
"""

from __future__ import annotations

import math
from typing import List, Optional

from sensor_msgs.msg import BatteryState
from std_srvs.srv import Trigger

from bev_energy_model.core.chain import CALIBRATION_MODES, ModelStage
from bev_energy_model.core.inputs import DEFAULT_LIMITS
from bev_energy_model.core.model import limit_names
from bev_energy_model.core.vehicle import PresetError
from bev_energy_model.nodes.common import (
    START_PARAMS,
    ChainNode,
    Counters,
    Param,
    ParamSet,
    StartupError,
    battery_state,
    data_qos,
    float_fields,
    guarded,
    max_gap_param,
    qos_depth_param,
    soc0_param,
    stamp_to_s,
    time_jump_reset_param,
    vehicle_param,
)
from bev_energy_model.nodes.diagnostics import DIAG_PARAMS, NodeDiagnostics
from bev_energy_model.nodes.process import run_node
from bev_energy_model.nodes.vehicle_overrides import vehicle_override_params
from bev_msgs.msg import DriveSample, EnergyTotals, ModelCalibration, PowertrainState

PARAMS = [
    vehicle_param(
        'vehicle preset name (bmw_i3_2014, bmw_i3_2014_epa, tum_i3_battery_identified) or YAML '
        'path; a change reloads the vehicle and resets the model',
        read_only=False,
    ),
    soc0_param('model SOC'),
    *vehicle_override_params('the model'),
    Param(
        'max_speed_mps',
        DEFAULT_LIMITS.max_speed_mps,
        'samples faster than this are rejected',
        'm/s',
        lo=1.0,
        hi=200.0,
    ),
    Param(
        'max_accel_mps2',
        DEFAULT_LIMITS.max_accel_mps2,
        'samples implying a larger |acceleration| are rejected',
        'm/s^2',
        lo=0.5,
        hi=100.0,
    ),
    Param(
        'max_grade_rad',
        DEFAULT_LIMITS.max_grade_rad,
        'samples with a larger |grade| are rejected',
        'rad',
        lo=0.0,
        hi=1.0,
    ),
    time_jump_reset_param('resets the model'),
    max_gap_param('restarts the time base: the gap is not integrated, SOC and totals are kept'),
    Param('totals_every_n', 1, 'publish energy_totals every N accepted samples', lo=1, hi=1000000),
    Param(
        'calibration',
        'apply',
        'online load calibration from the measured pack (pack/battery_state): apply = estimate '
        'it and run the chain with it (the open loop on model/open_loop/battery_state); estimate '
        '= publish model_calibration only, outputs open loop (when this node drives a simulated '
        'pack, as in bev run); off = none',
        choices=CALIBRATION_MODES,
        read_only=True,
    ),
    Param(
        'calibration_delay_s',
        20.0,
        'an estimate applies to samples this much stamp time after its window (the measured '
        'pack may arrive that much later than the drive samples without changing the result)',
        's',
        lo=0.0,
        hi=3600.0,
        read_only=True,
    ),
    Param(
        'measurement_max_gap_s',
        1.0,
        "the measured power at a sample's stamp is interpolated between measurements at most "
        'this far apart (else the sample has none)',
        's',
        lo=1e-3,
        hi=60.0,
        read_only=True,
    ),
    Param(
        'measurement_wait_s',
        30.0,
        'a sample waits at most this much stamp time for the measurement at its stamp',
        's',
        lo=0.1,
        hi=3600.0,
        read_only=True,
    ),
    Param(
        'measurement_is_step_mean',
        False,
        'a measured pack sample is the mean over the step that ends at it (a simulated pack '
        "driven by this node's step power, as pack_sim_node) instead of an instantaneous "
        'sample (a real sensor: the energy between two samples is their trapezoid)',
        read_only=True,
    ),
    Param(
        'reference_cycle',
        'udds',
        "shipped cycle of the calibrated consumption in model_calibration (the range's model "
        'prediction)',
        choices=('udds', 'hwfet', 'us06'),
        read_only=True,
    ),
    qos_depth_param(),
] + DIAG_PARAMS
# appended after the shared ones: the process start in separate processes (process.run_node)
PARAMS += START_PARAMS


class ModelNode(ChainNode):
    """The energy_model node: the streaming backward energy model, one step per DriveSample.

    Progress (read by the in-process pipeline): ``received`` drive samples, ``accepted`` ones
    (each published one powertrain_state), ``rejected`` ones (by reason in ``counters``).  The
    model and the calibration are core.chain.ModelStage (``self.stage``); this node converts
    the messages."""

    def __init__(self, name: str = 'energy_model', **kwargs):
        super().__init__(name, **kwargs)
        self.counters = Counters()
        self.params = ParamSet(self, PARAMS, on_change=self._param_changed)
        try:
            self.stage = ModelStage(self.params.values, reject=self._reject, note=self._note)
        except (PresetError, OSError) as exc:
            raise StartupError(str(exc)) from None
        qos = data_qos(self.params['qos_depth'])
        self._state_pub = self.create_publisher(PowertrainState, 'powertrain_state', qos)
        self._bs_pub = self.create_publisher(BatteryState, 'model/battery_state', qos)
        self._tot_pub = self.create_publisher(EnergyTotals, 'energy_totals', qos)
        self._cal_pub = self._ol_pub = None
        if self.mode != 'off':
            self._cal_pub = self.create_publisher(ModelCalibration, 'model_calibration', qos)
            # feedback from the pack, a later stage: not waited for at a stop
            self.subscribe(
                BatteryState, 'pack/battery_state', self._on_measurement, qos, upstream=False
            )
        if self.mode == 'apply':
            self._ol_pub = self.create_publisher(
                BatteryState, 'model/open_loop/battery_state', qos
            )
        self.subscribe(DriveSample, 'drive_sample', self._on_sample, qos)
        self.create_service(Trigger, '~/reset', guarded(self, self.counters, self._on_reset))
        self.received = 0
        self._limits_seen = 0
        self.calibrations = 0  # model_calibration messages published
        self.measurements = 0  # pack/battery_state messages received
        self._state_floats = float_fields(PowertrainState)
        self.diag = NodeDiagnostics(
            self,
            self.params,
            self.counters,
            lambda: (self.received, self.accepted),
            self._diag_extra,
        )
        self.get_logger().info(
            f'vehicle {self.vehicle.name!r} ({self.vehicle.mass_kg:g} kg), SOC0 '
            f'{self.model.soc:.3f}, calibration {self.mode}'
        )

    # -- the stage's state (read by diagnostics, the pipeline and the tests) --------------------
    vehicle = property(lambda self: self.stage.vehicle)
    model = property(lambda self: self.stage.model)
    cal = property(lambda self: self.stage.cal)
    mode = property(lambda self: self.stage.mode)
    accepted = property(lambda self: self.stage.accepted)
    resets = property(lambda self: self.stage.resets)
    last_reset = property(lambda self: self.stage.last_reset)
    time_base_restarts = property(lambda self: self.stage.time_base_restarts)
    last_time_base_restart = property(lambda self: self.stage.last_time_base_restart)
    segments = property(lambda self: self.stage.segments)

    def segment_totals(self) -> Optional[dict]:
        """Totals of the running segment (core.chain.ModelStage.segment_totals)."""
        return self.stage.segment_totals()

    @property
    def rejected(self) -> int:
        """Drive samples rejected by the input rules (a callback exception is not counted: see
        ``failed``; nor are measurements dropped by the calibration's rules)."""
        return sum(
            v
            for k, v in self.counters.items()
            if k != 'callback_exception' and not k.startswith('measurement_')
        )

    @property
    def failed(self) -> int:
        """Drive samples whose callback raised (neither accepted nor rejected; a bug, logged):
        ``received == accepted + rejected + failed``."""
        return self.received - self.accepted - self.rejected

    # -- parameters / reset ---------------------------------------------------------------------
    def _param_changed(self, name, value):
        if name in ('max_speed_mps', 'max_grade_rad', 'max_accel_mps2'):
            self.stage.update_limits()
        if name == 'vehicle':
            self.stage.set_vehicle(value)

    def _restart(self, why: str):
        self.stage.restart(why)

    def _note(self, level: str, text: str) -> None:
        log = self.get_logger()
        # one call site per severity: rclpy refuses a call site whose severity changes
        # (ValueError 'Logger severity cannot be changed between calls')
        if level == 'warn':
            log.warn(text)
        else:
            log.info(text)
        diag = getattr(self, 'diag', None)
        if diag is not None:
            diag.poke()

    def _diag_extra(self, end_of_period: bool):
        bits = self._limits_seen
        if end_of_period:
            self._limits_seen = 0
        names = limit_names(bits)
        out = {
            'limits_last_period': ','.join(names) if names else 'none',
            'limits_last_period_bits': bits,
            'accepted': self.accepted,
            'resets': self.resets,
            'last_reset': self.last_reset or 'none',
            'time_base_restarts': self.time_base_restarts,
            'last_time_base_restart': self.last_time_base_restart or 'none',
            'soc': self.model.soc,
            'calibration': self.mode,
        }
        c = self.cal
        if c is not None:
            out.update(
                {
                    'calibration_windows': c.windows,
                    'matched': c.matched,
                    'unmatched': c.unmatched,
                    'measurement_out_of_order': c.out_of_order,
                    'measurement_late': c.late,
                    'calibration_behind': c.behind,
                    'charging_samples': c.estimator.charging,
                }
            )
            if c.current is not None:
                cur = c.current
                out.update(
                    {
                        'rolling_factor': cur.rolling,
                        'aero_factor': cur.aero,
                        'mass_factor': cur.mass,
                        'aux_offset_w': cur.aux_offset_w(),
                    }
                )
        return [], out

    def _on_reset(self, request, response):
        self._restart('reset service')
        response.success = True
        response.message = f'model reset to SOC {self.model.soc:.4f}'
        return response

    # -- data -----------------------------------------------------------------------------------
    def _on_measurement(self, msg: BatteryState):
        """A measured pack sample: its power V*I (+ = discharging) joins the calibration's
        measurement stream (non-finite: a sample without a value)."""
        self.measurements += 1
        t = stamp_to_s(msg.header.stamp)
        self._publish_windows(self.stage.measurement(t, msg.voltage, -msg.current))

    def _publish_windows(self, windows):
        for w in windows:
            m = ModelCalibration(
                header=w.tag,
                **w.calibration.msg_fields(
                    w.consumption_wh_per_km, w.consumption_std_wh_per_km, w.reference_cycle
                ),
            )
            self._cal_pub.publish(m)
            self.calibrations += 1

    def _reject(self, reason: str, detail: str):
        n = self.counters.bump(reason)
        self.get_logger().warn(
            f'drive sample rejected: {detail} ({reason}: {n} so far)', throttle_duration_sec=5.0
        )
        self.diag.poke()

    def _on_sample(self, msg: DriveSample):
        self.received += 1
        t = stamp_to_s(msg.header.stamp)
        aux = msg.aux_power_w if msg.has_aux_power else None
        res = self.stage.sample(t, msg.speed_mps, msg.grade_rad, aux, msg.header)
        if res is None:
            return  # rejected (counted and logged by _reject)
        out = res.out
        state = self._to_state(msg, out)
        if not all(math.isfinite(getattr(state, f)) for f in self._state_floats):
            # must not happen (the stage checks the step's floats); never publish NaN
            return self._reject('non_finite_output', 'the model produced a non-finite value')
        self._limits_seen |= state.limits
        self._state_pub.publish(state)
        self._bs_pub.publish(self._to_battery_state(state))
        if self._ol_pub is not None:
            self._ol_pub.publish(self._open_loop_battery_state(msg.header, res.open_loop))
        if self.accepted % self.params['totals_every_n'] == 0:
            self._tot_pub.publish(self._totals(msg, out, res.duration_s))
        if res.windows:
            self._publish_windows(res.windows)

    def _to_state(self, sample: DriveSample, r) -> PowertrainState:
        s = PowertrainState()
        s.header = sample.header
        s.sequence = sample.sequence
        s.dt_s = r.dt_s
        s.speed_mps = r.speed_mps
        s.accel_mps2 = r.accel_mps2
        s.wheel_force_n = r.wheel_force_n
        s.wheel_torque_nm = r.wheel_torque_nm
        s.wheel_speed_radps = r.wheel_speed_radps
        s.wheel_power_w = r.wheel_power_w
        s.motor_speed_radps = r.motor_speed_radps
        s.motor_torque_nm = r.motor_torque_nm
        s.motor_efficiency = r.motor_efficiency
        s.motor_power_w = r.motor_power_w
        s.friction_brake_power_w = r.friction_brake_power_w
        s.aux_power_w = r.aux_power_w
        s.battery_power_w = r.battery_power_w
        s.battery_current_a = r.battery_current_a
        s.battery_voltage_v = r.battery_voltage_v
        s.battery_ocv_v = r.ocv_v
        s.battery_rc_voltage_v = r.rc_voltage_v
        s.soc = r.soc
        s.shortfall_power_w = r.shortfall_power_w
        s.mode = int(r.mode)
        s.limits = int(r.limits)
        return s

    def _open_loop_battery_state(self, header, r) -> BatteryState:
        """The preset's (uncalibrated) battery of a StepResult (location 'model_open_loop')."""
        cap = float(self.vehicle.capacity_ah)
        return battery_state(
            header,
            r.battery_voltage_v,
            r.battery_current_a,
            'model_open_loop',
            percentage=r.soc,
            charge_ah=r.soc * cap,
            capacity_ah=cap,
            design_capacity_ah=cap,
        )

    def _to_battery_state(self, s: PowertrainState) -> BatteryState:
        cap = float(self.vehicle.capacity_ah)
        # the model has no thermal state: temperature stays NaN (unmeasured)
        return battery_state(
            s.header,
            s.battery_voltage_v,
            s.battery_current_a,
            'model',
            percentage=s.soc,
            charge_ah=s.soc * cap,
            capacity_ah=cap,
            design_capacity_ah=cap,
        )

    @staticmethod
    def _totals(sample: DriveSample, r, duration_s: float) -> EnergyTotals:
        """EnergyTotals from the cumulative fields of the latest StepResult."""
        return EnergyTotals(
            header=sample.header,
            duration_s=duration_s,
            distance_m=r.distance_m,
            battery_energy_wh=r.battery_energy_wh,
            battery_internal_energy_wh=r.battery_internal_energy_wh,
            regen_energy_wh=r.regen_wh,
            wheel_energy_wh=r.wheel_traction_wh - r.wheel_braking_wh,
            rotor_kinetic_energy_wh=r.rotor_ke_wh,
            gearbox_loss_wh=r.gearbox_loss_wh,
            motor_loss_wh=r.motor_loss_wh,
            battery_loss_wh=r.battery_loss_wh,
            friction_brake_energy_wh=r.friction_brake_wh,
            aux_energy_wh=r.aux_wh,
            consumption_wh_per_km=(
                r.battery_energy_wh / (r.distance_m / 1000.0) if r.distance_m >= 100.0 else 0.0
            ),
        )


def main(args: Optional[List[str]] = None) -> int:
    """``ros2 run bev_energy_model model_node [--ros-args ...]`` (``args``: sys.argv if None)."""
    return run_node(lambda a: ModelNode(), args)


if __name__ == '__main__':
    raise SystemExit(main())
