"""arrival_node: will the car arrive at the end of the planned route, and with what SOC?

Holds the latest ``route_plan`` (bev_msgs/RoutePlan, latched) and tracks progress along it by the
distance driven (``drive_sample`` speed integrated, trapezoid); every ``publish_period_s`` of
input time (1 Hz by default; the stamps of ``soc_estimate`` / ``drive_sample``, so a replay at
any speed records one estimate per second of drive) it publishes ``arrival_estimate``
(bev_msgs/ArrivalEstimate): distance and energy to go with bounds, the SOC on arrival with bounds,
the probability of arriving above the minimum SOC and the margin.  The estimate is
``core.arrival.ArrivalEstimator``'s: the plan's synthetic speed profile through the backward
chain once per plan (cached), then a cheap linear update per estimate with the SOC estimate now
(``soc_estimate``: SOC and its variance) and the model calibration now (``model_calibration``:
bev_msgs/ModelCalibration, when a node publishes it; without it the preset prior, and
/diagnostics says so).  The aux draw ahead: the plan's, or "as now": the drive samples' aux power
(HVAC + LV network, an EMA) relaxing as ``core.forecast.HvacBelief`` says towards the ambient
temperature's steady demand (without aux power in the drive samples: the preset's aux power).

Topics
  route_plan              bev_msgs/RoutePlan        in   latched (reliable, transient-local);
                                                         out (latched) with ``route_file``
  soc_estimate            bev_msgs/SocEstimate      in   SOC and its variance
  drive_sample            bev_msgs/DriveSample      in   speed -> distance; aux power, ambient
  model_calibration       bev_msgs/ModelCalibration in   optional: the calibration now
  battery_state_topic     sensor_msgs/BatteryState  in   the measured pack: battery temperature
                                                         (regen limit), optional
  bms_soc_topic           sensor_msgs/BatteryState  in   the BMS's reported SoC (percentage),
                                                         optional: the SOC on arrival starts
                                                         from it (below)
  arrival_estimate        bev_msgs/ArrivalEstimate  out  every publish_period_s of input time,
                                                         and at once on a new plan

SOC basis (``core.forecast``, "SOC basis"; ``soc_basis`` of the estimate): the SOC a driver sees
on arrival is the one the car's BMS reports.  With ``bms_soc_topic`` set (``bev replay`` of a
``bev import-tum`` bag sets ``reference/bms_soc``, the log's SoC), the SOC now is the last BMS
reading held within ``bms_max_age_s`` of input time, carried to now by the change of
``soc_estimate`` since the reading (the EKF's change over seconds is its coulomb count), with
``ForecastConfig.bms_soc_std`` as its 1 sigma: ``soc_basis`` "bms"; else ``soc_estimate`` with
its variance: "ekf".  ``ekf_soc_now`` is the EKF's either way.

Answers (``status`` and ``message`` of the estimate; logged; in /diagnostics):
  a plan that cannot be driven (no segments, NaN / negative / absurd lengths, speeds, stops,
  elevations, unknown aux mode or origin)  -> PLAN_REJECTED, the reason naming the segment and
  field; the old plan is dropped too (a new plan means the old one no longer holds);
  a plan whose end is behind the car when it arrives (shorter than the distance driven since its
  origin)  -> PLAN_BEHIND;  driven past the end  -> ARRIVED;
  a plan far longer than a full pack could ever drive  -> UNREACHABLE (not simulated).
  No estimate field is ever NaN (non-finite numbers are counted as ``nonfinite_output`` and
  replaced by 0).
Input rules (counted by reason, logged throttled): ``drive_sample_invalid`` (non-finite,
negative or above max_speed_mps), ``drive_sample_stamp_not_increasing``, ``soc_estimate_invalid``
(non-finite SOC or variance), ``bms_soc_invalid`` (a percentage that is not finite or not in
[0, 1]: the reading before it is kept); a stamp more than ``time_jump_reset_s`` back restarts
the distance (a looped bag: the plan's origin restarts with it).

``route_file`` (a plan CSV, ``bev route from-trip``): the node reads it at start-up (a file that
cannot be read or driven is a start-up error) and publishes it latched on ``route_plan``, as a
navigation stack would; it takes it, like any plan, from its own subscription (``bev run`` /
``bev replay --route ROUTE.csv`` set it, and the builder waits until the node holds it before the
drive starts).  A plan without ``start_distance_m`` starts where the car is when it arrives.

Costs: a new plan builds the profile and runs the chain once (~0.1-0.5 s for 200 km: the
callback blocks for that long); an estimate is ~0.1 ms (bench/bench_route.py).
"""

from __future__ import annotations

import bisect
from collections import deque
import math
import time
from typing import List, Optional

from sensor_msgs.msg import BatteryState

from bev_energy_model.core.arrival import (
    ArrivalConfig,
    ArrivalEstimator,
    calibration_from_fields,
    prior_calibration,
)
from bev_energy_model.core.arrival_types import ARRIVAL_SUMMARY_FIELDS
from bev_energy_model.core.chain.model_stage import vehicle_as_set
from bev_energy_model.core.forecast import ForecastConfig
from bev_energy_model.core.route import PlanError, read_plan_csv
from bev_energy_model.core.vehicle import PresetError, load_vehicle
from bev_energy_model.nodes.arrival_params import PARAMS
from bev_energy_model.nodes.common import (
    ChainNode,
    Counters,
    ParamSet,
    StartupError,
    data_qos,
    latched_qos,
    stamp_to_s,
)
from bev_energy_model.nodes.diagnostics import WARN, NodeDiagnostics
from bev_energy_model.nodes.process import run_node
from bev_energy_model.nodes.route_msgs import plan_from_msg, plan_to_msg
from bev_msgs.msg import (
    ArrivalEstimate,
    DriveSample,
    ModelCalibration,
    SocEstimate,
)
from bev_msgs.msg import RoutePlan as RoutePlanMsg

_STATUS = {
    ArrivalEstimate.STATUS_OK: 'ok',
    ArrivalEstimate.STATUS_NO_PLAN: 'no_plan',
    ArrivalEstimate.STATUS_WAITING: 'waiting',
    ArrivalEstimate.STATUS_ARRIVED: 'arrived',
    ArrivalEstimate.STATUS_PLAN_REJECTED: 'plan_rejected',
    ArrivalEstimate.STATUS_PLAN_BEHIND: 'plan_behind',
    ArrivalEstimate.STATUS_UNREACHABLE: 'unreachable',
}
_CORE_STATUS = {
    'ok': ArrivalEstimate.STATUS_OK,
    'arrived': ArrivalEstimate.STATUS_ARRIVED,
    'unreachable': ArrivalEstimate.STATUS_UNREACHABLE,
}


def _ema_step(prev: Optional[float], x: float, dt: float, tau: float) -> float:
    if prev is None:
        return x
    return prev + (1.0 - math.exp(-max(dt, 0.0) / tau)) * (x - prev)


class ArrivalNode(ChainNode):
    """The arrival node (see the module doc).  Progress (read by tests and the pipeline):
    ``received`` inputs handled (soc_estimate + drive_sample), ``published`` estimates."""

    def __init__(self, name: str = 'arrival', **kwargs):
        super().__init__(name, **kwargs)
        self.counters = Counters()
        self.params = ParamSet(self, PARAMS)
        p = self.params
        try:
            self.vehicle = load_vehicle(p['vehicle'])
        except (PresetError, OSError) as exc:
            raise StartupError(str(exc)) from None
        self.vehicle = vehicle_as_set(self.vehicle, p.values)
        self._own_plan = None
        if p['route_file']:
            try:
                self._own_plan = plan_to_msg(read_plan_csv(p['route_file']))
            except (PlanError, OSError, ValueError) as exc:
                raise StartupError(f'route_file {p["route_file"]}: {exc}') from None
        fc = ForecastConfig(confidence=p['confidence'])
        self.config = ArrivalConfig(
            forecast=fc, min_soc=None if p['min_soc'] < 0 else p['min_soc']
        )
        self.est = ArrivalEstimator(self.vehicle, self.config)
        qos = data_qos(p['qos_depth'])
        self._pub = self.create_publisher(ArrivalEstimate, 'arrival_estimate', qos)
        self.subscribe(RoutePlanMsg, 'route_plan', self._on_plan, latched_qos(), latched=True)
        self._inputs = [
            self.subscribe(SocEstimate, 'soc_estimate', self._on_soc, qos),
            self.subscribe(DriveSample, 'drive_sample', self._on_drive, qos),
        ]
        self.subscribe(ModelCalibration, 'model_calibration', self._on_calibration, qos)
        if p['battery_state_topic']:
            self.subscribe(BatteryState, p['battery_state_topic'], self._on_battery, qos)
        if p['bms_soc_topic']:
            self.subscribe(BatteryState, p['bms_soc_topic'], self._on_bms, qos)
        # the last BMS reading: (stamp [s], SoC, the EKF's SOC then or None)
        self._bms: Optional[tuple] = None
        self.bms_received = 0
        self.received = 0
        self.soc_received = 0
        self.drive_received = 0
        self.published = 0
        self.plans_received = 0
        self.plans_rejected = 0
        self.time_resets = 0
        self.gap_restarts = 0  # forward stamp jumps beyond max_gap_s
        self.update_ms = 0.0
        self.last: Optional[ArrivalEstimate] = None
        self._plan_state = ArrivalEstimate.STATUS_NO_PLAN
        self._plan_message = 'no route_plan received'
        self._plan_id = ''
        self._plan_msg = None
        self._origin_m: Optional[float] = None
        self._calibration = None
        self._calibration_stamp: Optional[float] = None
        self._battery_c: Optional[float] = None
        self._clear_drive()
        self._soc: Optional[float] = None
        self._soc_var = 0.0
        self._t_pub: Optional[float] = None
        self._last_header = None
        self._pending: deque = deque()  # (stamp, header, soc, var, src) awaiting the distance
        self.diag = NodeDiagnostics(
            self,
            self.params,
            self.counters,
            lambda: (self.received, self.published),
            self._diag_extra,
            not_rejections=('nonfinite_output',),
        )
        if self._own_plan is not None:  # latched: late subscribers (a recorder) get it too
            self._plan_pub = self.create_publisher(RoutePlanMsg, 'route_plan', latched_qos())
            self._plan_pub.publish(self._own_plan)

    # -- diagnostics ---------------------------------------------------------------------------
    def _diag_extra(self, end_of_period: bool):
        problems = []
        st = self._plan_state
        if st == ArrivalEstimate.STATUS_PLAN_REJECTED:
            problems.append((WARN, f'route plan rejected: {self._plan_message}'))
        elif st == ArrivalEstimate.STATUS_PLAN_BEHIND:
            problems.append((WARN, f'route plan behind the car: {self._plan_message}'))
        elif st == ArrivalEstimate.STATUS_UNREACHABLE:
            problems.append((WARN, f'route plan unreachable: {self._plan_message}'))
        if self.counters.get('nonfinite_output', 0):
            problems.append((WARN, 'non-finite estimate numbers replaced by 0: see the log'))
        values = {
            'status': _STATUS.get(self.last.status if self.last else st, str(st)),
            'plan_id': self._plan_id,
            'plans_received': self.plans_received,
            'plans_rejected': self.plans_rejected,
            'soc_basis': self.last.soc_basis if self.last else '',
            'bms_readings': self.bms_received,
            'calibration_source': (
                'model_calibration'
                if self._calibration is not None
                else 'preset prior (no model_calibration received)'
            ),
            'distance_driven_m': self.distance_m,
            'update_ms': self.update_ms,
            'chain_runs': self.est.chain_runs,
            'time_base_restarts': self.time_resets,
            'gap_restarts': self.gap_restarts,
        }
        if self.est.plan is not None:
            values['plan_length_m'] = self.est.plan.length_m
            values['plan_segments'] = len(self.est.plan)
        if self.last is not None:
            values.update(
                progress_m=self.last.progress_m,
                distance_to_go_m=self.last.distance_to_go_m,
                soc_at_arrival=self.last.soc_at_arrival,
                probability_arrival=self.last.probability_arrival,
                margin_m=self.last.margin_m,
            )
        return problems, values

    def _reject(self, reason: str, detail: str):
        n = self.counters.bump(reason)
        self.get_logger().warn(f'{detail} ({reason}: {n} so far)', throttle_duration_sec=5.0)
        self.diag.poke()

    # -- distance ------------------------------------------------------------------------------
    def _clear_drive(self):
        self.distance_m = 0.0
        self.speed_mps = 0.0
        self._drive_t: Optional[float] = None
        self._drive_t0: Optional[float] = None
        self._hist_t: deque = deque(maxlen=40000)  # (stamp, distance): ~1 h at 10 Hz
        self._hist_d: deque = deque(maxlen=40000)
        self._aux_now: Optional[float] = None
        self._has_aux = False
        self._ambient: Optional[float] = None

    def _distance_at(self, t: float) -> Optional[float]:
        """Distance driven at stamp t (interpolated; the oldest kept before it; None while t is
        ahead of the last drive sample)."""
        if self._drive_t is None:
            return None
        if t > self._drive_t:
            return None
        ts = self._hist_t
        i = bisect.bisect_left(ts, t)
        if i == 0:
            return self._hist_d[0]
        t0, t1 = ts[i - 1], ts[i]
        d0, d1 = self._hist_d[i - 1], self._hist_d[i]
        return d0 + (d1 - d0) * (t - t0) / (t1 - t0) if t1 > t0 else d1

    def _on_drive(self, msg: DriveSample):
        self.received += 1
        self.drive_received += 1
        t = stamp_to_s(msg.header.stamp)
        v = msg.speed_mps
        if not (math.isfinite(t) and math.isfinite(v) and 0 <= v <= self.params['max_speed_mps']):
            return self._reject('drive_sample_invalid', f'drive sample ignored: speed {v!r} m/s')
        dt = 0.0
        if self._drive_t is not None:
            dt = t - self._drive_t
            if dt <= 0:
                if dt < -self.params['time_jump_reset_s']:
                    self._time_reset(t)
                    dt = 0.0
                else:
                    return self._reject(
                        'drive_sample_stamp_not_increasing',
                        f'drive sample ignored: stamp {t:.9f} after {self._drive_t:.9f}',
                    )
            elif dt > self.params['max_gap_s']:
                self._gap_restart(t, dt)
                dt = 0.0
            else:
                self.distance_m += 0.5 * (v + self.speed_mps) * dt
        if self._drive_t0 is None:
            self._drive_t0 = t
        self._drive_t, self.speed_mps = t, v
        self._hist_t.append(t)
        self._hist_d.append(self.distance_m)
        hv = self.config.forecast.hvac
        if msg.has_aux_power and math.isfinite(msg.aux_power_w) and msg.aux_power_w >= 0:
            self._has_aux = True
            self._aux_now = _ema_step(self._aux_now, float(msg.aux_power_w), dt, hv.now_time_s)
        if msg.has_ambient_temperature and math.isfinite(msg.ambient_temperature_c):
            self._ambient = _ema_step(
                self._ambient, float(msg.ambient_temperature_c), dt, hv.ambient_window_s
            )
        if self._origin_m is None and self._plan_msg is not None:
            self._anchor()
        self._last_header = msg.header
        self._flush()
        if self._soc is None and self._due(t):  # no SOC yet: the status, once per period
            self._t_pub = t
            self._emit(msg.header, self.distance_m, None, 0.0, ('ekf', None))

    def _gap_restart(self, t: float, gap: float):
        """A forward stamp jump beyond max_gap_s: the integral restarts at t (the gap adds no
        distance), the distance driven and the plan's progress are kept."""
        self.gap_restarts += 1
        self.get_logger().warn(
            f'drive sample stamp jumped forward by {gap:.6g} s > max_gap_s '
            f'{self.params["max_gap_s"]:g} s: no distance added across the gap'
        )
        self._hist_t.clear()
        self._hist_d.clear()
        self.diag.poke()

    def _time_reset(self, t: float):
        self.time_resets += 1
        self.get_logger().warn(
            f'time jumped back to {t:.3f} s: the distance driven restarts at 0 (and an '
            'origin-at-stamp plan with it)'
        )
        self._clear_drive()
        self._t_pub = None
        self._pending.clear()
        if self._plan_msg is not None and self._plan_msg.origin == RoutePlanMsg.ORIGIN_AT_STAMP:
            self._origin_m = 0.0
        self.diag.poke()

    # -- other inputs --------------------------------------------------------------------------
    def _on_soc(self, msg: SocEstimate):
        self.received += 1
        self.soc_received += 1
        if not (math.isfinite(msg.soc) and math.isfinite(msg.soc_variance)):
            return self._reject('soc_estimate_invalid', f'soc_estimate ignored: soc {msg.soc!r}')
        first = self._soc is None
        self._soc = float(msg.soc)
        self._soc_var = max(float(msg.soc_variance), 0.0)
        t = stamp_to_s(msg.header.stamp)
        if first or self._due(t):
            self._t_pub = t
            self._pending.append((t, msg.header, *self._soc_now(t)))
            self._flush()

    def _soc_now(self, t: Optional[float]):
        """(SOC, variance, (basis, the EKF's SOC)) the estimate starts from at input time ``t``
        (module doc, SOC basis); (None, 0, ('ekf', None)) before the first soc_estimate."""
        b, e = self._bms, self._soc
        if e is None:
            return None, 0.0, ('ekf', None)
        if b is not None and t is not None and abs(t - b[0]) <= self.params['bms_max_age_s']:
            carried = b[1] + (e - b[2] if b[2] is not None else 0.0)
            carried = min(1.0, max(0.0, carried))  # (a count past full or empty ends there)
            return carried, self.config.forecast.bms_soc_std**2, ('bms', e)
        return e, self._soc_var, ('ekf', e)

    def _on_bms(self, msg: BatteryState):
        self.bms_received += 1
        pct = msg.percentage
        if not (math.isfinite(pct) and 0.0 <= pct <= 1.0):
            return self._reject('bms_soc_invalid', f'BMS SoC ignored: percentage {pct!r}')
        self._bms = (stamp_to_s(msg.header.stamp), float(pct), self._soc)

    def _on_calibration(self, msg: ModelCalibration):
        fields = {k: getattr(msg, k) for k in msg.get_fields_and_field_types() if k != 'header'}
        self._calibration = calibration_from_fields(fields, self.config.forecast.calibration)
        self._calibration_stamp = stamp_to_s(msg.header.stamp)

    def _on_battery(self, msg: BatteryState):
        tb = msg.temperature
        self._battery_c = float(tb) if math.isfinite(tb) else None

    # -- the pipeline's view --------------------------------------------------------------------
    def ready(self) -> bool:
        """The inputs are matched and the own plan (``route_file``) is held: the builder spins
        until this holds before the drive starts."""
        if self._own_plan is not None and self.plans_received == 0:
            return False
        return all(s.get_publisher_count() >= 1 for s in self._inputs)

    def release_pending(self) -> None:
        """The end of a process (nodes.process.run_node): as :meth:`flush_final`."""
        self.flush_final()

    def flush_final(self) -> None:
        """The end of the input: the estimates still waiting for a later drive sample are made
        with the last distance driven (nothing more is coming)."""
        while self._pending:
            _, header, soc, var, src = self._pending.popleft()
            self._emit(header, self.distance_m, soc, var, src)

    def summary_items(self):
        """The last estimate for the run's summary (``arrival``)."""
        e = self.last
        if e is None:
            return {}
        return {
            'arrival': {
                'status': _STATUS.get(e.status, str(e.status)),
                'message': e.message,
                'plan_id': e.plan_id,
                'estimates': self.published,
                'calibrated': bool(e.calibrated),
                'stamp_s': stamp_to_s(e.header.stamp),
                **{k: float(getattr(e, k)) for k in ARRIVAL_SUMMARY_FIELDS},
            }
        }

    # -- plans ---------------------------------------------------------------------------------
    def _on_plan(self, msg: RoutePlanMsg):
        self.plans_received += 1
        self._plan_msg = None
        self._origin_m = None
        self._plan_id = str(msg.plan_id)
        self.last = None
        self.est.clear()
        try:
            plan = plan_from_msg(msg)
        except PlanError as exc:
            return self._plan_failed(ArrivalEstimate.STATUS_PLAN_REJECTED, str(exc), msg.header)
        self._plan_msg = msg
        self._plan = plan
        self._anchor()
        t = stamp_to_s(msg.header.stamp)
        self.get_logger().info(
            f'route plan {plan.plan_id!r}: {len(plan)} segments, {plan.length_m / 1000:.1f} km, '
            f'{plan.time_s / 60:.0f} min, {plan.stops} stops'
        )
        if self._plan_msg is None:
            return  # _anchor found it behind the car and answered
        header = msg.header if t > 0 else self._last_header
        if header is None:
            return  # no input time yet to stamp an answer with: the first input answers
        self._emit(header, self.distance_m, *self._soc_now(stamp_to_s(header.stamp)))

    def _anchor(self):
        """The plan's origin in distance driven, once the drive has reached its stamp."""
        msg, plan = self._plan_msg, self._plan
        if plan.start_distance_m is not None:
            origin = plan.start_distance_m
        else:
            t = stamp_to_s(msg.header.stamp)
            if t <= 0:
                origin = self.distance_m
            else:
                origin = self._distance_at(t)
                if origin is None:
                    return  # the drive has not reached the plan's stamp yet
        self._origin_m = float(origin)
        progress = self.distance_m - self._origin_m
        if progress > plan.length_m + self.config.arrived_m:
            self._plan_msg = None
            self._origin_m = None
            return self._plan_failed(
                ArrivalEstimate.STATUS_PLAN_BEHIND,
                f'the plan is {plan.length_m:.0f} m long but {progress:.0f} m were driven since '
                'its origin: it ends behind the car',
                msg.header,
            )
        try:
            t0 = time.perf_counter()
            self.est.set_plan(
                plan,
                self._soc if self._soc is not None else self.vehicle.soc_initial,
                self._cal_now(),
                self.speed_mps,
                self._battery_c,
            )
            build = 1000.0 * (time.perf_counter() - t0)
        except PlanError as exc:
            self._plan_msg = None
            self._origin_m = None
            return self._plan_failed(ArrivalEstimate.STATUS_PLAN_REJECTED, str(exc), msg.header)
        self._plan_state = ArrivalEstimate.STATUS_OK
        self._plan_message = ''
        if self.est.unreachable:
            self._plan_state = ArrivalEstimate.STATUS_UNREACHABLE
            self._plan_message = f'{plan.length_m / 1000:.0f} km: far beyond a full pack'
            self.get_logger().error(
                f'route plan {plan.plan_id!r} unreachable: '
                f'{plan.length_m / 1000:.0f} km is beyond any charge'
            )
        else:
            self.get_logger().info(f'route plan profile and chain built in {build:.0f} ms')
        self.diag.poke()

    def _plan_failed(self, status: int, why: str, header):
        self.plans_rejected += 1
        self._plan_state = status
        self._plan_message = why
        self.est.clear()
        self.get_logger().error(f'route plan {self._plan_id!r} not used: {why}')
        self.diag.poke()
        self._publish_status(status, why, header)

    def _cal_now(self):
        if self._calibration is not None:
            return self._calibration
        t = 0.0
        if self._drive_t is not None and self._drive_t0 is not None:
            t = self._drive_t - self._drive_t0
        return prior_calibration(
            self.vehicle, self.config.forecast.calibration, self.distance_m, t
        )

    # -- estimates -----------------------------------------------------------------------------
    def _due(self, t: float) -> bool:
        if self._t_pub is None:
            return True
        return (
            t >= self._t_pub + self.params['publish_period_s']
            or t < self._t_pub - self.params['time_jump_reset_s']
        )

    def _distance_for(self, t: float) -> Optional[float]:
        """The distance driven at stamp t; None while the drive sample at or after t has not
        arrived (the topics are not synchronised: the estimate waits for it, so it does not
        depend on which callback ran first).  No drive samples at all: 0; none for a second of
        input time: the last distance (the drive stopped publishing)."""
        if self._drive_t is None:
            return 0.0
        if t - self._drive_t > 1.0:
            return self.distance_m
        return self._distance_at(t)

    def _flush(self):
        while self._pending:
            t, header, soc, var, src = self._pending[0]
            d = self._distance_for(t)
            if d is None:
                return
            self._pending.popleft()
            self._emit(header, d, soc, var, src)

    def _emit(self, header, distance_m: float, soc: Optional[float], soc_var: float, src):
        if self._plan_msg is None:
            return self._publish_status(self._plan_state, self._plan_message, header)
        if self._origin_m is None:
            return self._publish_status(
                ArrivalEstimate.STATUS_WAITING,
                "waiting for the drive to reach the plan's stamp",
                header,
            )
        if soc is None:
            return self._publish_status(
                ArrivalEstimate.STATUS_WAITING, 'waiting for the first soc_estimate', header
            )
        t0 = time.perf_counter()
        r = self.est.estimate(
            distance_m - self._origin_m,
            soc,
            soc_var,
            self._cal_now(),
            hvac_now_w=self._hvac_now(),
            ambient_c=self._ambient,
            aux_given_w=None if self._has_aux else float(self.vehicle.aux_power_w),
        )
        self.update_ms = 1000.0 * (time.perf_counter() - t0)
        out = ArrivalEstimate()
        if header is not None:
            out.header = header
        out.status = _CORE_STATUS[r.status]
        out.message = r.message
        out.plan_id = self._plan_id
        fields = r.msg_fields()
        out.calibrated = self._calibration is not None
        fields.pop('calibrated')
        bad = [k for k, v in fields.items() if not math.isfinite(v)]
        if bad:
            self.counters.bump('nonfinite_output')
            self.get_logger().error(
                f'non-finite estimate fields {", ".join(bad)} replaced by 0',
                throttle_duration_sec=5.0,
            )
        for k, v in fields.items():
            setattr(out, k, float(v) if math.isfinite(v) else 0.0)
        self._send(out, src)

    def _hvac_now(self) -> float:
        if self._aux_now is None:
            return 0.0
        return max(self._aux_now - self.config.forecast.base_load_w, 0.0)

    def _publish_status(self, status: int, why: str, header):
        out = ArrivalEstimate()
        if header is not None:
            out.header = header
        out.status = status
        out.message = why
        out.plan_id = self._plan_id
        out.calibrated = self._calibration is not None
        out.confidence = float(self.params['confidence'])
        soc, _, src = self._soc_now(stamp_to_s(header.stamp) if header else None)
        out.soc_now = float(soc) if soc is not None else 0.0
        out.progress_m = 0.0
        self._send(out, src)

    def _send(self, out: ArrivalEstimate, src):
        """Publish ``out`` with its SOC's source ``src`` = (basis, the EKF's SOC or None)."""
        out.soc_basis = src[0]
        out.ekf_soc_now = float(src[1]) if src[1] is not None else 0.0
        self.last = out
        self._pub.publish(out)
        self.published += 1


def main(args: Optional[List[str]] = None) -> int:
    """``ros2 run bev_energy_model arrival_node [--ros-args ...]`` (``args``: sys.argv if None)."""
    return run_node(lambda a: ArrivalNode(), args)


if __name__ == '__main__':
    raise SystemExit(main())
