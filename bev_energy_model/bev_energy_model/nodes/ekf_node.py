"""ekf_node: SOC and remaining-range estimation from the measured pack voltage and current.

Every measured sample (sensor_msgs/BatteryState on ``pack/battery_state``) is one EKF step
(bev_energy_model.core.ekf.SocEkf: predict with the measured current over the time since the
previous sample, update with the terminal voltage, innovation gate; the battery temperature of
the message drives the temperature terms).  The filter's settings are the vehicle's EKF
calibration (``core.ekf.config_for_vehicle``: e.g. ``tum_i3_battery_identified``'s real-pack
error model) unless a parameter sets them (see nodes/ekf_params.py).  With ``soc0`` -1 (the
default) the first voltage cold-starts the filter as a BMS reads the pack at wake-up.  Where the
measurements have a gap of more than ``measurement_timeout_s`` of stamp time, the model's
current from ``powertrain_state`` drives the prediction instead (``current_measured`` false,
process noise inflated).  The two inputs are put in stamp order first
(core.input_order.FallbackOrder): the model samples wait until the gap is certain, i.e. a
measurement after it has arrived, or none has arrived for ``measurement_timeout_s`` of arrival
time (steady clock), so that a measurement that is merely later than the model's sample
(another process, another hop) is never taken for time going backwards.  The range
(core.range_estimator.RangeEstimator) uses the distance integrated from ``drive_sample`` and
the measured battery energy (integral of V*I); its consumption blends the history of the drive
with a model's (inverse variance): the calibrated model's consumption on
its reference drive from ``model_calibration`` (model_node's load calibration) when a node
publishes it and ``use_model_calibration`` is on, else the preset's on ``reference_cycle``.  A
range estimate at stamp t uses the latest calibration stamped at or before
``t - calibration_delay_s`` and waits until a later one has arrived (the calibration stream is in
stamp order, so the choice does not depend on callback order), or until the measurements are
``calibration_delay_s`` + 30 s past t (the calibration stalled).

Topics
  pack/battery_state   sensor_msgs/BatteryState   in   measured V, I (I < 0 while discharging)
  powertrain_state     bev_msgs/PowertrainState   in   model current (fallback only)
  drive_sample         bev_msgs/DriveSample       in   speed -> distance for the range
  model_calibration    bev_msgs/ModelCalibration  in   the calibrated model's consumption (range)
  soc_estimate         bev_msgs/SocEstimate       out  one per step
  range_estimate       bev_msgs/RangeEstimate     out  every range_every_n steps
  ekf/battery_state    sensor_msgs/BatteryState   out  percentage = EKF SOC (0..1), charge from it
Service
  ~/reset              std_srvs/Trigger           filter back to soc0 and P0, range history cleared
                                                  (a loaded state not yet resumed is discarded)

State file (``state_file``; core/ekf/state_file.py: JSON with schema version and checksum, written
atomically: temp file + fsync + rename):
  at start   loaded and checked; a missing, unreadable, truncated, corrupt, other-vehicle or
             other-battery-model file is a warning (log and /diagnostics) and the filter starts as
             without one (soc0, or the cold start); never a crash.
  first measurement  the state is resumed there (``SocEkf.resume``): the rest since the saved
             stamp relaxes the RC voltages, the hysteresis and the model error, and after a rest of
             2 min or more the first voltage is an at-rest reading (or, inconsistent with the
             saved SOC - charged or used while off - a cold start from it).  A state saved more
             than ``future_tolerance_s`` (1 h) after that measurement is refused as future-dated
             (warning, cold start).  ``state_resume``: ``continue`` (default) = the input
             continues the stream the state came from: measurements (and model-current steps)
             stamped at or before the saved stamp are already in the state and are dropped
             (``skipped_before_state``) until the input passes it (a restart after kill -9, a
             replay restarted from its start); ``new_drive`` = the input is a new drive
             (``bev run`` / ``bev replay``): resumed at its first measurement, a start before the
             saved stamp (two logs overlapping in time) counting as no rest (said so).
  refused    an existing file that was refused is moved aside to ``<state_file>.refused``
             (``.refused.1``, ...) before the first save, never overwritten or deleted.
  saved      every ``state_save_period_s`` of stamp time (0 = never periodically), at shutdown
             (SIGINT / SIGTERM: ``close``), and at the end of an in-process run
             (``end_of_input``, called by the pipeline when every sample has gone through; an
             interrupted ``bev run`` / ``bev replay`` leaves the file as it was).  A failed save is
             logged, counted (``state_save_errors``) and a WARN; the old file stays intact.

Input rules (counted by reason in ``counters``, logged (throttled), reported in /diagnostics):
  measurement (pack/battery_state):
    ``measurement_invalid_current``       non-finite current: sample rejected (no step)
    ``measurement_current_out_of_range``  current outside [-(max_charge_current_a +
                                          current_margin_a), max_discharge_current_a +
                                          current_margin_a] of the vehicle: sample rejected
    ``measurement_invalid_voltage``       non-finite voltage: predict with the current only
    ``measurement_voltage_out_of_range``  voltage outside [min_voltage_v - voltage_margin_v,
                                          max_voltage_v + voltage_margin_v] of the vehicle: an
                                          invalid measurement, predict with the current only
    ``stamp_not_increasing``              a stamp before the previous measurement's (by less
                                          than 1 s), or the same stamp (a duplicate): rejected
    ``measurement_late``                  a stamp the filter has already passed on the model
                                          current (the measurements had stopped for longer
                                          than the timeout, then came back late): not used
  A measurement stamp more than 1 s before the previous measurement's (sim time jumped back, a
  bag looped) restarts the time base (that step has dt = 0; the estimate is kept: the pack did
  not change) and says so (a warning, ``time_base_restarts`` in /diagnostics); so does a model
  sample more than 1 s back while the measurements have stopped, and a filter step more than
  ``max_gap_s`` (default 60 s, core.inputs.MAX_GAP_S) after the last one, whichever input it
  takes (a gap that must not be one prediction: a stamp jumping forward 10^6 s would drain the
  SOC; checked in core.chain.EkfStage._run, on the steps core/input_order.py returns).  A
  shorter gap (missing samples) is one prediction over the whole interval with the current of
  the sample that ends it; beyond ``measurement_timeout_s`` the model current fills the gap
  (the model samples inside it, in stamp order).
  A rejected measurement publishes no soc_estimate.
  drive_sample: ``drive_sample_invalid`` (non-finite, negative or above max_speed_mps speed) and
  ``drive_sample_stamp_not_increasing`` are ignored for the distance; a stamp more than 1 s
  back or more than ``max_gap_s`` ahead restarts the distance history (the gap adds no
  distance; ``distance_restarts`` in /diagnostics).

Diagnostics (/diagnostics, see nodes/diagnostics.py): rates of pack/battery_state in and
soc_estimate out, rejections by reason, ``nis_window_mean`` (WARN above diag_warn_nis, ERROR
above diag_error_nis; at -1 the calibration's ``nis_window_warn`` / ``nis_window_error``: 3 / 10
with white noise, where a consistent filter reads about 1, 0.005 / 0.05 for the TUM i3's
correlated real-pack error model, above every fit trip's window mean), ``gate_rejected``,
``reinit_count`` (WARN in a period with a divergence re-initialisation), ``status`` (WARN while
NO_MEASUREMENT), ``soc``, ``soc_3sigma``, ``model_error_std_v`` (the slow model error's sigma
now), ``update_weight`` (< 1: the evidence bound held the last update back),
``time_base_restarts``; the re-initialisations by kind (``events.cold_start``,
``events.rest_reading``, ``events.rest_cold_start``, ``events.divergence``) and the last one
(``last_event``, ``last_event_stamp``: every STATUS_REINITIALISED estimate is one of them); the
calibration in use; the state file: ``state_file``, ``state_status`` (``none``, ``missing: ...``,
``loaded: ...``, ``refused: <why>``, ``resumed: <rest>``), ``state_saves``, ``state_saved_stamp``,
``state_save_errors``, ``skipped_before_state`` (WARN in the period of a refusal or a failed
save).  ekf/battery_state carries the battery temperature the filter used.

Parameters: the table is in ``nodes/ekf_params.py`` (long enough for a module of its own).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
import time
from typing import List, Optional

from rclpy.clock import Clock as SteadyClock
from rclpy.clock import ClockType
from sensor_msgs.msg import BatteryState
from std_srvs.srv import Trigger

from bev_energy_model.core.chain import EkfStage
from bev_energy_model.core.ekf import battery_calibration_of, load_state, save_state
from bev_energy_model.core.vehicle import PresetError, load_vehicle
from bev_energy_model.nodes.common import (
    ChainNode,
    Counters,
    ParamSet,
    StartupError,
    battery_state,
    data_qos,
    guarded,
    stamp_to_s,
)
from bev_energy_model.nodes.diagnostics import ERROR, WARN, NodeDiagnostics
from bev_energy_model.nodes.ekf_params import PARAMS, filter_config, nis_thresholds, range_config
from bev_energy_model.nodes.process import run_node
from bev_msgs.msg import (
    DriveSample,
    ModelCalibration,
    PowertrainState,
    RangeEstimate,
    SocEstimate,
)

_STATUS_NAMES = {
    SocEstimate.STATUS_OK: 'ok',
    SocEstimate.STATUS_CONVERGING: 'converging',
    SocEstimate.STATUS_NO_MEASUREMENT: 'no_measurement',
    SocEstimate.STATUS_REINITIALISED: 'reinitialised',
}


class EkfNode(ChainNode):
    """The soc_ekf node: SOC EKF and remaining-range estimate from the measured pack.

    Progress (read by the in-process pipeline): ``received`` measurements (each one handled:
    estimated from or rejected), ``published`` soc_estimate messages.  The estimation itself is
    core.chain.EkfStage (``self.stage``); this node converts the messages."""

    def __init__(self, name: str = 'soc_ekf', **kwargs):
        super().__init__(name, **kwargs)
        self.counters = Counters()
        self.params = ParamSet(self, PARAMS, on_change=self._param_changed)
        p = self.params
        try:
            self.vehicle = load_vehicle(p['vehicle'])
            self.config, given = filter_config(self.vehicle, p.values)
            self.range_config = range_config(p.values)
        except (PresetError, ValueError, TypeError) as exc:
            raise StartupError(str(exc)) from None
        path = p['state_file']
        if path and Path(path).is_dir():
            raise StartupError(f'state_file {path}: is a directory (a file path is expected)')
        self.stage = EkfStage(
            self.vehicle,
            self.config,
            self.range_config,
            p.values,
            soc0=self._soc0(),
            reject=self._reject,
            count=self.counters.bump,
            note=self._log,
            before_step=self._before_step,
            on_estimate=self._publish_estimate,
            on_range=self._publish_range,
            after_step=self._after_step,
            on_restart=self._on_restart,
            calibration_expected=lambda: self.count_publishers('model_calibration') > 0,
        )
        cal = battery_calibration_of(self.vehicle)
        self.calibration = self.vehicle.name if cal else 'none'
        shown = {k: v for k, v in given.items() if not isinstance(v, bool)}
        self.get_logger().info(
            f"EKF for '{self.vehicle.name}': "
            + (
                f'calibration {self.calibration} ({len(cal)} settings)'
                if cal
                else 'no calibration'
            )
            + (f', set here: {shown}' if shown else '')
            + f'; state {list(self.ekf.state_names)}'
        )
        qos = data_qos(p['qos_depth'])
        self._soc_pub = self.create_publisher(SocEstimate, 'soc_estimate', qos)
        self._range_pub = self.create_publisher(RangeEstimate, 'range_estimate', qos)
        self._bs_pub = self.create_publisher(BatteryState, 'ekf/battery_state', qos)
        self.subscribe(BatteryState, 'pack/battery_state', self._on_measurement, qos)
        self.subscribe(PowertrainState, 'powertrain_state', self._on_model, qos)
        self.subscribe(DriveSample, 'drive_sample', self._on_drive, qos)
        if p['use_model_calibration']:
            self.subscribe(ModelCalibration, 'model_calibration', self._on_calibration, qos)
        self.create_service(Trigger, '~/reset', guarded(self, self.counters, self._on_reset))
        self.received = 0
        self.published = 0
        self._reinit_seen = 0
        self._events_to_report: List[str] = []  # state-file warnings for the next /diagnostics
        self._last_voltage_v = 0.0
        # the model current stands in when the measurements have stopped: noticed on a steady
        # clock, since then nothing else may arrive (input_order.FallbackOrder.poll)
        self._order_timer = self.create_timer(
            0.25,
            guarded(self, self.counters, self._poll_order),
            clock=SteadyClock(clock_type=ClockType.STEADY_TIME),
        )
        # the state file: loaded now, resumed at the first step (see the module doc)
        self.state_path: Optional[Path] = Path(path) if path else None
        self.state_status = 'none'
        self.state_saves = 0
        self.state_save_errors = 0
        self.skipped_before_state = 0
        self._resume_state: Optional[dict] = None
        self._keep_refused = False  # a refused file is moved aside before the first save
        self._saved_t: Optional[float] = None
        self.resume_report = None
        self.diag = NodeDiagnostics(
            self,
            self.params,
            self.counters,
            lambda: (self.received, self.published),
            self._diag_extra,
        )
        if self.state_path is not None:
            self._load_state_file()

    # -- the stage's state (read by diagnostics, the pipeline and the tests) --------------------
    ekf = property(lambda self: self.stage.ekf)
    range = property(lambda self: self.stage.range)
    order = property(lambda self: self.stage.order)
    steps = property(lambda self: self.stage.steps)
    last = property(lambda self: self.stage.last)
    _t = property(lambda self: self.stage.t)
    energy_wh = property(lambda self: self.stage.energy_wh)
    distance_m = property(lambda self: self.stage.distance_m)
    time_resets = property(lambda self: self.stage.time_resets)
    distance_restarts = property(lambda self: self.stage.distance_restarts)
    events = property(lambda self: self.stage.events)
    last_event = property(lambda self: self.stage.last_event)
    ranges_published = property(lambda self: self.stage.ranges_published)
    calibrations_received = property(lambda self: self.stage.calibrations_received)

    def _diag_extra(self, end_of_period: bool):
        p = self.params
        out = self.last
        problems = [(WARN, why) for why in self._events_to_report]
        if end_of_period:
            self._events_to_report = []
        values = {
            'steps': self.steps,
            'time_base_restarts': self.time_resets,
            'distance_restarts': self.distance_restarts,
            'model_current_steps': self.order.fallback_steps,
            'calibration': self.calibration,
            'state_file': str(self.state_path) if self.state_path else '',
            'state_status': self.state_status,
            'state_saves': self.state_saves,
            'state_saved_stamp': self._saved_t if self._saved_t is not None else '',
            'state_save_errors': self.state_save_errors,
            'skipped_before_state': self.skipped_before_state,
            'range_charged_wh': self.stage.range.charged_wh,
            'range_charging_s': self.stage.range.charging_s,
        }
        values.update({f'events.{k}': v for k, v in self.events.items()})
        if self.last_event is not None:
            values['last_event'] = self.last_event[1]
            values['last_event_stamp'] = self.last_event[0]
        if out is not None:
            nis = out.nis_window_mean
            warn_nis, error_nis = nis_thresholds(self.config, p.values)
            if nis > error_nis:
                problems.append((ERROR, f'NIS window mean {nis:.3g} > {error_nis:g}'))
            elif nis > warn_nis:
                problems.append((WARN, f'NIS window mean {nis:.3g} > {warn_nis:g}'))
            if out.reinit_count > self._reinit_seen:
                problems.append((WARN, f'divergence: re-initialised ({out.reinit_count} so far)'))
            if out.status == SocEstimate.STATUS_NO_MEASUREMENT:
                problems.append((WARN, 'no voltage measurement: predicting only'))
            if end_of_period:
                self._reinit_seen = out.reinit_count
            values.update(
                {
                    'status': _STATUS_NAMES.get(out.status, str(out.status)),
                    'nis_window_mean': nis,
                    'gate_rejected': out.rejected_count,
                    'reinit_count': out.reinit_count,
                    'update_count': out.update_count,
                    'soc': out.soc,
                    'soc_3sigma': 3.0 * math.sqrt(max(out.soc_variance, 0.0)),
                    'model_error_std_v': out.model_error_std_v,
                    'update_weight': out.update_weight,
                }
            )
        return problems, values

    def _note(self, level: int, text: str) -> None:
        """Log a state-file event and report it (WARN) in the next /diagnostics period."""
        log = self.get_logger()
        if level >= WARN:
            log.warn(text)
            self._events_to_report.append(text)
            self.diag.poke()
        else:
            log.info(text)

    # -- the state file ------------------------------------------------------------------------
    def _load_state_file(self) -> None:
        start = 'a cold start from the first voltage' if self._soc0() is None else 'soc0'
        ld = load_state(self.state_path, self.ekf)
        if ld.ok:
            self._resume_state = ld.state
            notes = f' ({"; ".join(ld.notes)})' if ld.notes else ''
            self.state_status = f'loaded: {ld.reason}{notes}'
            self._note(0, f'state file {ld.reason}{notes}: resumed at the first measurement')
        else:
            what = 'missing' if not self.state_path.exists() else 'refused'
            self._keep_refused = what == 'refused'
            self.state_status = f'{what}: {ld.reason}'
            self._note(WARN, f'state file {what}: {ld.reason}; starting with {start}')

    def _resume(self, t: float, temperature_c: Optional[float]) -> bool:
        """At the first step after loading a state: resume it (True), or drop a step the state
        already holds (False; ``state_resume`` continue)."""
        st = self._resume_state
        saved = float(st['stamp_s'])
        tol = self.ekf.cfg.future_tolerance_s
        if self.params['state_resume'] == 'continue' and t <= saved and saved - t <= tol:
            self.skipped_before_state += 1
            if self.skipped_before_state == 1:
                self._note(
                    0,
                    f'input stamped {t:.3f} s, at or before the saved state ({saved:.3f} s): '
                    'those steps are in the state already; dropped until the input passes it',
                )
            return False
        self._resume_state = None
        rep = self.ekf.resume(st, t, temperature_c)
        self.resume_report = rep
        if rep.applied:
            self.state_status = f'resumed: {rep.reason}'
            self._note(WARN if rep.negative_rest else 0, f'state file {rep.reason}')
        else:
            self.state_status = f'refused: {rep.reason}'
            self._keep_refused = True
            start = 'a cold start from the first voltage' if self._soc0() is None else 'soc0'
            self._note(WARN, f'state file refused: {rep.reason}; starting with {start}')
        return True

    def save_state_file(self) -> bool:
        """Save the filter state (stamp of the last step) to ``state_file`` now; False when there
        is none, nothing to save yet (no step since start: a loaded file stays as it is) or the
        write failed (logged, counted, the old file intact)."""
        if self.state_path is None or self._t is None:
            return False
        try:
            if self._keep_refused and self.state_path.exists():
                self._keep_refused_file()
            save_state(self.state_path, self.ekf.export_state(self._t))
        except (OSError, ValueError) as exc:
            self.state_save_errors += 1
            self._note(WARN, f'state file {self.state_path}: save failed ({exc})')
            return False
        self._saved_t = self._t
        self.state_saves += 1
        return True

    def _keep_refused_file(self) -> None:
        """Before the first save over a file that was refused (another vehicle's, a corrupt
        one): move it aside to ``<state_file>.refused[.N]`` - never deleted unasked."""
        p = self.state_path
        k = 0
        while True:
            keep = p.with_name(p.name + '.refused' + (f'.{k}' if k else ''))
            if not keep.exists():
                break
            k += 1
        os.replace(p, keep)
        self._keep_refused = False
        self._note(WARN, f'state file: the refused {p} was kept as {keep}')

    def end_of_input(self) -> None:
        """The in-process pipeline's end (every sample has gone through): save the state."""
        self.save_state_file()

    def close(self) -> None:
        """Shutdown (nodes.process.run_node): save the state."""
        self.save_state_file()

    def summary_items(self) -> dict:
        """What the pipeline summary reports of this node (``bev run`` / ``bev replay``)."""
        out = {
            'ekf_calibration': self.calibration,
            'ekf_events': {k: v for k, v in self.events.items() if v},
        }
        if self.state_path is not None:
            out.update(
                ekf_state_file=str(self.state_path),
                ekf_state_status=self.state_status,
                ekf_state_saved_stamp_s=self._saved_t,
            )
            rep = self.resume_report
            if rep is not None and rep.applied:
                out['ekf_state_rest_s'] = rep.rest_s
        return out

    def _reject(self, reason: str, detail: str):
        n = self.counters.bump(reason)
        self.get_logger().warn(f'{detail} ({reason}: {n} so far)', throttle_duration_sec=5.0)
        self.diag.poke()

    # -- state ---------------------------------------------------------------------------------
    def _soc0(self) -> Optional[float]:
        s = self.params['soc0']
        return None if s < 0 else s

    def _param_changed(self, name, value):
        if name == 'measurement_timeout_s':
            self.order.timeout_s = value

    def _on_reset(self, request, response):
        self.stage.reset(self._soc0())
        if self._resume_state is not None:
            self._resume_state = None
            self.state_status = 'discarded by ~/reset (not resumed)'
        response.success = True
        s0 = self._soc0()
        response.message = f'EKF reset (SOC0 {"preset" if s0 is None else f"{s0:.4f}"})'
        self._reinit_seen = 0
        self.get_logger().info(response.message)
        return response

    # -- inputs (messages -> the stage) --------------------------------------------------------
    def _on_drive(self, msg: DriveSample):
        self.stage.drive(
            stamp_to_s(msg.header.stamp),
            msg.speed_mps,
            msg.aux_power_w if msg.has_aux_power else None,
        )

    def _on_calibration(self, msg: ModelCalibration):
        """The calibrated model's consumption on its reference drive, in stamp order."""
        self.stage.calibration(
            stamp_to_s(msg.header.stamp),
            msg.consumption_wh_per_km,
            msg.consumption_std_wh_per_km,
            msg.reference_cycle,
        )

    @property
    def range_pending(self) -> int:
        """Range updates waiting for their distance or their calibration."""
        return self.stage.range_pending

    def release_pending(self) -> None:
        """The end of a process (nodes.process.run_node, after the queued input): the range
        updates still waiting for a calibration or a distance are published with what arrived."""
        self.flush_ranges_final()

    def flush_ranges_final(self) -> None:
        """Publish the waiting range updates with what has arrived (the in-process pipeline at
        its end, when every calibration the model published has been received)."""
        self.stage.flush_ranges_final()

    def _on_measurement(self, msg: BatteryState):
        self.received += 1
        # BatteryState: current negative while discharging
        self.stage.measurement(
            stamp_to_s(msg.header.stamp),
            -msg.current,
            msg.voltage,
            msg.temperature,
            msg.header,
            time.monotonic(),
        )

    def _on_model(self, msg: PowertrainState):
        t = stamp_to_s(msg.header.stamp)
        self.stage.model_current(t, msg.battery_current_a, msg.header, time.monotonic())

    def _poll_order(self):
        self.stage.poll(time.monotonic())

    # -- the stage's hooks ----------------------------------------------------------------------
    def _log(self, level: str, text: str) -> None:
        log = self.get_logger()
        # one call site per severity: rclpy refuses a call site whose severity changes
        # (ValueError 'Logger severity cannot be changed between calls')
        if level == 'warn':
            log.warn(text)
        else:
            log.info(text)

    def _on_restart(self, kind: str) -> None:
        self._saved_t = None  # the periodic saves restart with the time base
        self.diag.poke()

    def _before_step(self, t: float, temperature_c: Optional[float]) -> bool:
        return self._resume_state is None or self._resume(t, temperature_c)

    def _publish_estimate(self, t, header, out, current_a, voltage_v) -> None:
        est = SocEstimate(header=header, **out.msg_fields())
        self._soc_pub.publish(est)
        self.published += 1
        self._bs_pub.publish(self._battery_state(header, out, current_a, voltage_v))

    def _publish_range(self, header, r) -> None:
        self._range_pub.publish(RangeEstimate(header=header, **r.msg_fields()))

    def _after_step(self, t: float) -> None:
        per = self.params['state_save_period_s']
        if self.state_path is not None and per > 0:
            if self._saved_t is None or t - self._saved_t >= per:
                self.save_state_file()

    def _battery_state(self, header, out, current_a, voltage_v) -> BatteryState:
        if voltage_v is not None:
            self._last_voltage_v = float(voltage_v)
        # voltage: the latest measured terminal voltage; temperature: the battery temperature
        # the filter used (NaN until a measurement carried one)
        return battery_state(
            header,
            self._last_voltage_v,
            current_a,
            'ekf',
            percentage=out.soc,
            charge_ah=out.soc * out.capacity_ah,
            capacity_ah=out.capacity_ah,
            design_capacity_ah=float(self.vehicle.capacity_ah),
            temperature_c=self.stage.last_temp_c,
        )


def main(args: Optional[List[str]] = None) -> int:
    """``ros2 run bev_energy_model ekf_node [--ros-args ...]`` (``args``: sys.argv if None)."""
    return run_node(lambda a: EkfNode(), args)


if __name__ == '__main__':
    raise SystemExit(main())
