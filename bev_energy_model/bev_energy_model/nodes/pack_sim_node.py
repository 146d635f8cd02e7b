"""pack_sim_node: the "real" pack the EKF observes (truth battery + noisy, biased sensors).

Driven by the energy model's battery power demand; the truth battery differs from the model's
(capacity, R0, OCV offset, RC branch, an extra slow RC branch).  Noise is seeded: the same
parameters give the same measurements, run after run.

Topics
  powertrain_state     bev_msgs/PowertrainState    in   reliable, keep-last qos_depth
  pack/battery_state   sensor_msgs/BatteryState    out  measured voltage and current (current < 0
                                                        while discharging, as BatteryState
                                                        defines); unmeasured fields (percentage,
                                                        charge, temperature) are NaN as
                                                        BatteryState defines
  pack/truth           bev_msgs/PackTruth          out  the truth SOC etc., for evaluation only
Service
  ~/reset              std_srvs/Trigger            truth back to soc0, noise generator re-seeded

Input rules (a rejected powertrain_state is counted by reason, logged (throttled), not answered):
  ``non_finite`` battery power; ``stamp_not_increasing``: a stamp at or before the previous one
  (a duplicate or a small step back); ``rejected_input``: anything else the truth pack refuses.
  A state with dt_s = 0 after the first (the model restarted), a stamp more than
  ``time_jump_reset_s`` before the previous one (sim time jumped back) or more than
  ``max_gap_s`` (default 60 s, core.inputs.MAX_GAP_S) after it (a gap that must not be
  integrated as one step: a stamp jumping forward 10^6 s would drain the truth pack) restarts
  the time base and keeps the truth state (the physical pack does not reset), and says so (a
  warning, ``time_base_restarts`` in /diagnostics).  Huge power demands are limited by the
  pack's current and voltage limits (``limited`` in PackTruth, ``limited_last_period`` in
  /diagnostics).

Diagnostics (/diagnostics, see nodes/diagnostics.py): rates of powertrain_state in and
pack/battery_state out, rejections by reason, ``time_base_restarts``, ``limited_last_period``,
``soc_truth``.
"""

from __future__ import annotations

import math
from typing import List, Optional

from sensor_msgs.msg import BatteryState
from std_srvs.srv import Trigger

from bev_energy_model.core.pack import PackTruthParams, TruthPack
from bev_energy_model.core.vehicle import PresetError, load_vehicle
from bev_energy_model.nodes.common import (
    START_PARAMS,
    ChainNode,
    Counters,
    Param,
    ParamSet,
    StartupError,
    battery_state,
    data_qos,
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
from bev_msgs.msg import PackTruth, PowertrainState

PARAMS = [
    vehicle_param(
        "vehicle preset name or YAML path (the truth pack starts from this preset's battery)"
    ),
    soc0_param('truth SOC'),
    Param(
        'capacity_scale',
        1.0,
        'truth capacity / model capacity',
        '1',
        lo=0.3,
        hi=2.0,
        read_only=True,
    ),
    Param('r0_scale', 1.0, 'truth R0 / model R0', '1', lo=0.1, hi=10.0, read_only=True),
    Param(
        'ocv_offset_v',
        0.0,
        'offset added to the OCV table',
        'V',
        lo=-50.0,
        hi=50.0,
        read_only=True,
    ),
    Param(
        'rc1_scale',
        1.0,
        "truth R1 / model R1 (the model's RC branch)",
        '1',
        lo=0.0,
        hi=10.0,
        read_only=True,
    ),
    Param(
        'rc2_r_ohm',
        0.0,
        'resistance of the extra RC branch; 0 = none',
        'ohm',
        lo=0.0,
        hi=2.0,
        read_only=True,
    ),
    Param(
        'rc2_tau_s',
        600.0,
        'time constant of the extra RC branch',
        's',
        lo=1.0,
        hi=1e5,
        read_only=True,
    ),
    Param(
        'voltage_noise_std_v',
        0.0,
        'Gaussian noise on the measured voltage, 1 sigma',
        'V',
        lo=0.0,
        hi=50.0,
        read_only=True,
    ),
    Param(
        'current_noise_std_a',
        0.0,
        'Gaussian noise on the measured current, 1 sigma',
        'A',
        lo=0.0,
        hi=100.0,
        read_only=True,
    ),
    Param(
        'voltage_bias_v',
        0.0,
        'constant offset of the voltage sensor',
        'V',
        lo=-50.0,
        hi=50.0,
        read_only=True,
    ),
    Param(
        'current_bias_a',
        0.0,
        'constant offset of the current sensor (+ = reads more discharge)',
        'A',
        lo=-100.0,
        hi=100.0,
        read_only=True,
    ),
    Param('seed', 0, 'seed of the sensor noise', lo=0, hi=2**31 - 1, read_only=True),
    qos_depth_param(),
    time_jump_reset_param('restarts the time base (the truth state is kept)'),
    max_gap_param('restarts the time base (the truth state is kept; the gap is not integrated)'),
] + DIAG_PARAMS
# appended after the shared ones: the process start in separate processes (process.run_node)
PARAMS += START_PARAMS


class PackSimNode(ChainNode):
    """The pack_sim node: a truth battery driven by the model's power demand, noisy sensors."""

    def __init__(self, name: str = 'pack_sim', **kwargs):
        super().__init__(name, **kwargs)
        self.counters = Counters()
        self.params = ParamSet(self, PARAMS)
        p = self.params
        try:
            self.vehicle = load_vehicle(p['vehicle'])
            truth = PackTruthParams(
                capacity_scale=p['capacity_scale'],
                r0_scale=p['r0_scale'],
                ocv_offset_v=p['ocv_offset_v'],
                rc1_scale=p['rc1_scale'],
                rc2_r_ohm=p['rc2_r_ohm'],
                rc2_tau_s=p['rc2_tau_s'],
                soc0=None if p['soc0'] < 0 else p['soc0'],
                voltage_noise_std_v=p['voltage_noise_std_v'],
                current_noise_std_a=p['current_noise_std_a'],
                voltage_bias_v=p['voltage_bias_v'],
                current_bias_a=p['current_bias_a'],
                seed=p['seed'],
            )
        except (PresetError, ValueError) as exc:
            raise StartupError(str(exc)) from None
        self.pack = TruthPack(self.vehicle, truth)
        qos = data_qos(p['qos_depth'])
        self._bs_pub = self.create_publisher(BatteryState, 'pack/battery_state', qos)
        self._truth_pub = self.create_publisher(PackTruth, 'pack/truth', qos)
        self.subscribe(PowertrainState, 'powertrain_state', self._on_state, qos)
        self.create_service(Trigger, '~/reset', guarded(self, self.counters, self._on_reset))
        self.steps = 0
        self.received = 0
        self.restarts = 0
        self.resets = 0  # by the ~/reset service
        self._last_t = None
        self._limited = 0
        self.diag = NodeDiagnostics(
            self, self.params, self.counters, lambda: (self.received, self.steps), self._diag_extra
        )

    def _diag_extra(self, end_of_period: bool):
        n = self._limited
        if end_of_period:
            self._limited = 0
        return [], {
            'time_base_restarts': self.restarts,
            'limited_last_period': n,
            'soc_truth': self.pack.soc,
        }

    def _reject(self, reason: str, detail: str):
        n = self.counters.bump(reason)
        self.get_logger().warn(
            f'powertrain_state rejected: {detail} ({reason}: {n} so far)',
            throttle_duration_sec=5.0,
        )
        self.diag.poke()

    def _on_reset(self, request, response):
        soc0 = self.params['soc0']
        self.pack.reset(None if soc0 < 0 else soc0)
        self.resets += 1
        self.steps = 0
        self._last_t = None
        response.success = True
        response.message = f'truth pack reset to SOC {self.pack.soc:.4f}'
        self.get_logger().info(response.message)
        return response

    def _on_state(self, msg: PowertrainState):
        self.received += 1
        t = stamp_to_s(msg.header.stamp)
        if not (math.isfinite(msg.battery_power_w) and math.isfinite(t)):
            return self._reject('non_finite', f'battery_power_w={msg.battery_power_w!r}')
        if msg.dt_s == 0.0 and self.steps > 0:
            # the model restarted (reset or a jump back in time): restart the time base, keep the
            # truth state (the physical pack does not reset with the model)
            self.pack.restart_clock()
            self.restarts += 1
        elif self._last_t is not None and t <= self._last_t:
            back = self._last_t - t
            if back > self.params['time_jump_reset_s'] > 0.0:
                self.pack.restart_clock()
                self.restarts += 1
                self.get_logger().warn(
                    f'time jumped back by {back:.3f} s: restarting the time base '
                    '(truth state kept)'
                )
                self.diag.poke()
            else:
                return self._reject(
                    'stamp_not_increasing', f'stamp {t:.9f} after {self._last_t:.9f}'
                )
        elif self._last_t is not None and t - self._last_t > self.params['max_gap_s']:
            gap = t - self._last_t
            self.pack.restart_clock()
            self.restarts += 1
            self.get_logger().warn(
                f'stamp gap of {gap:.6g} s > max_gap_s {self.params["max_gap_s"]:g} s: '
                'restarting the time base (truth state kept, the gap is not integrated)'
            )
            self.diag.poke()
        try:
            s = self.pack.step(t, msg.battery_power_w)
        except ValueError as exc:
            return self._reject('rejected_input', str(exc))
        self._last_t = t
        self.steps += 1
        if s.limited:
            self._limited += 1
        # what the sensors measure: voltage and current; SOC, charge and temperature stay NaN
        bs = battery_state(
            msg.header,
            s.measured_voltage_v,
            s.measured_current_a,
            'pack',
            design_capacity_ah=float(self.vehicle.capacity_ah),
        )
        self._bs_pub.publish(bs)
        tr = PackTruth()
        tr.header = msg.header
        tr.sequence = msg.sequence
        tr.soc = s.soc
        tr.current_a = s.current_a
        tr.voltage_v = s.voltage_v
        tr.power_w = s.power_w
        tr.ocv_v = s.ocv_v
        tr.rc1_voltage_v = s.rc1_voltage_v
        tr.rc2_voltage_v = s.rc2_voltage_v
        tr.capacity_ah = self.pack.capacity_ah
        tr.limited = s.limited
        self._truth_pub.publish(tr)


def main(args: Optional[List[str]] = None) -> int:
    """``ros2 run bev_energy_model pack_sim_node [--ros-args ...]`` (``args``: sys.argv if
    None)."""
    return run_node(lambda a: PackSimNode(), args)


if __name__ == '__main__':
    raise SystemExit(main())
