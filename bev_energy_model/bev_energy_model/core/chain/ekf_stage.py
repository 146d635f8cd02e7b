"""The EKF stage (ekf_node's logic without ROS): measured pack samples, model-current samples,
drive samples and model calibrations in; SOC estimates and range estimates out.

The rules are ekf_node's (documented in nodes/ekf_node.py): the measurement checks (rejections
reported through ``reject(reason, detail)``), the stamp ordering of measurements and the
model-current fallback (core.input_order.FallbackOrder; ``now`` is the arrival time on a
steady clock), the filter step (core.ekf.SocEkf), the measured energy integral (trapezoid of
V*I), the distance integrated from the drive samples and interpolated at a measurement's stamp,
and the range (core.range_estimator.RangeEstimator), which waits for the distance at its stamp
and for the calibration stamped at or before ``t - calibration_delay_s``.

What a node does around it comes in through hooks: ``before_step(t, temperature_c) -> bool``
(False: drop the step: a state file that already holds it), ``on_estimate(t, tag, out,
current_a, voltage_v)`` (each filter step, core.ekf.EkfOutput), ``on_range(tag,
range_output)``, ``count(reason)`` (counted, not logged), ``after_step(t)`` (periodic state
saves), ``on_restart(kind)`` (a time-base restart, kind 'measurement' or 'fallback': a stamp
back, or a filter step more than ``max_gap_s`` after the last one), ``note(level, text)`` (a log
line) and ``calibration_expected() -> bool`` (a calibration source exists: the range waits for
it).  ``values``: the node's parameter values (ekf_node's names).  ``distance_restarts``: drive
samples that restarted the distance integral (a stamp more than 1 s back or more than
``max_gap_s`` ahead: the gap adds no distance).
"""

from __future__ import annotations

import bisect
from collections import deque
import math
from typing import Any, Callable, Mapping, Optional

from .. import input_order
from ..ekf import (
    EVENT_COLD_START,
    EVENT_DIVERGENCE,
    EVENT_NAMES,
    EVENT_NONE,
    EVENT_REST_COLD_START,
    EVENT_REST_READING,
    SocEkf,
)
from ..range_estimator import RangeConfig, RangeEstimator

#: a range estimate stops waiting for a calibration when the measurements are this much past
#: the point it waits for (calibration_delay_s) [s]: the calibration stream stalled
CALIBRATION_STALL_S = 30.0

#: /diagnostics keys of the re-initialisation kinds (core EVENT_*)
EVENT_KEYS = {
    EVENT_COLD_START: 'cold_start',
    EVENT_REST_READING: 'rest_reading',
    EVENT_REST_COLD_START: 'rest_cold_start',
    EVENT_DIVERGENCE: 'divergence',
}


def _ignore(*_args) -> None:
    return None


def _true(*_args) -> bool:
    return True


def _false() -> bool:
    return False


class EkfStage:
    """See the module doc.  ``config``: the filter's EkfConfig; ``range_config``: RangeConfig."""

    def __init__(
        self,
        vehicle,
        config,
        range_config: RangeConfig,
        values: Mapping[str, Any],
        soc0: Optional[float] = None,
        reject: Callable[[str, str], None] = _ignore,
        count: Callable[[str], Any] = _ignore,
        note: Callable[[str, str], None] = _ignore,
        before_step: Callable[[float, Optional[float]], bool] = _true,
        on_estimate: Callable[..., None] = _ignore,
        on_range: Callable[[Any, Any], None] = _ignore,
        after_step: Callable[[float], None] = _ignore,
        on_restart: Callable[[str], None] = _ignore,
        calibration_expected: Callable[[], bool] = _false,
    ):
        self.vehicle = vehicle
        self.config = config
        self.values = values
        self.reject = reject
        self.count = count
        self.note = note
        self.before_step = before_step
        self.on_estimate = on_estimate
        self.on_range = on_range
        self.after_step = after_step
        self.on_restart = on_restart
        self.calibration_expected = calibration_expected
        self.order = input_order.FallbackOrder(values['measurement_timeout_s'])
        self.ekf = SocEkf(vehicle, config, soc0=soc0)
        self.range = RangeEstimator(vehicle, range_config)
        self.ranges_published = 0
        self.calibrations_received = 0
        self.time_resets = 0
        self.distance_restarts = 0
        self.events = {k: 0 for k in EVENT_KEYS.values()}
        self.last_event: Optional[tuple] = None  # (stamp, kind)
        self.clear()

    def clear(self):
        self._t: Optional[float] = None  # stamp of the last filter step
        self.order.reset()
        self._last_power_w = 0.0  # measured power of the last step (energy integral)
        self.energy_wh = 0.0  # measured battery energy, + = net discharge
        self.distance_m = 0.0
        self._drive_t: Optional[float] = None
        self._drive_v = 0.0
        self._hist_t: deque = deque(maxlen=4096)  # (stamp, distance) of recent drive samples
        self._hist_d: deque = deque(maxlen=4096)
        # measured aux power of the drive samples: integral [J] and time [s] with it, per sample
        # cumulative (the range's preset side before the first calibration: the mean so far)
        self._hist_aux: deque = deque(maxlen=4096)
        self._aux_j = 0.0
        self._aux_s = 0.0
        self._drive_aux: Optional[float] = None
        self._aux_first: Optional[float] = None
        self._pending: deque = deque()  # range updates waiting for the distance at their stamp
        self._cals: deque = deque()  # (stamp, (Wh/km, std, cycle) or None) of model_calibration
        self._cal_last_t = -math.inf  # stamp of the latest calibration received
        self.steps = 0
        self.last = None
        self.last_temp_c = math.nan

    def reset(self, soc0: Optional[float]) -> None:
        """Filter back to ``soc0`` and P0, range history cleared."""
        self.ekf.reset(soc0)
        self.range.reset()
        self.clear()

    @property
    def t(self) -> Optional[float]:
        """Stamp of the last filter step (None before the first)."""
        return self._t

    # -- inputs --------------------------------------------------------------------------------
    def drive(self, t: float, v: float, aux_power_w: Optional[float] = None) -> None:
        """A drive sample (stamp, speed, measured aux power [W] or None): the distance for the
        range, and the drive's mean aux power for its preset side before the first
        calibration."""
        if not (math.isfinite(t) and math.isfinite(v) and 0 <= v <= self.values['max_speed_mps']):
            return self.reject('drive_sample_invalid', f'drive sample ignored: speed {v!r} m/s')
        if aux_power_w is not None and not (math.isfinite(aux_power_w) and aux_power_w >= 0.0):
            aux_power_w = None  # the model node rejects it; here it only goes unused
        if self._drive_t is not None:
            dt = t - self._drive_t
            if dt <= 0:
                if dt < -1.0:  # the source restarted its time: restart the integral
                    return self._restart_distance(t, v)
                return self.reject(
                    'drive_sample_stamp_not_increasing',
                    f'drive sample ignored: stamp {t:.9f} after {self._drive_t:.9f}',
                )
            if dt > self.values['max_gap_s']:  # a gap that adds no distance
                return self._restart_distance(t, v)
            self.distance_m += 0.5 * (v + self._drive_v) * dt
            if aux_power_w is not None and self._drive_aux is not None:
                self._aux_j += 0.5 * (aux_power_w + self._drive_aux) * dt
                self._aux_s += dt
        if aux_power_w is not None and self._aux_first is None:
            self._aux_first = float(aux_power_w)
        self._drive_t, self._drive_v, self._drive_aux = t, v, aux_power_w
        self._hist_t.append(t)
        self._hist_d.append(self.distance_m)
        self._hist_aux.append((self._aux_j, self._aux_s))
        self._flush_ranges()

    def _restart_distance(self, t: float, v: float) -> None:
        """Restart the distance integral at (t, v): the time base of the drive samples jumped
        (back, or forward by more than max_gap_s); the distance so far is kept."""
        self.distance_restarts += 1
        self._drive_t = t
        self._drive_v = v
        self._drive_aux = None  # no aux integral across the jump
        self._hist_t.clear()
        self._hist_d.clear()
        self._hist_aux.clear()
        self._hist_t.append(t)
        self._hist_d.append(self.distance_m)
        self._hist_aux.append((self._aux_j, self._aux_s))

    def _distance_at(self, t: float) -> Optional[float]:
        """Distance at stamp t, interpolated between the drive samples around it; None while
        the drive sample at or after t has not arrived (the topics are not synchronised, so the
        range waits for it: the result does not depend on which callback ran first)."""
        if self._drive_t is None:
            return 0.0
        if t > self._drive_t:
            if t - self._drive_t > self.values['measurement_timeout_s']:
                return self.distance_m  # no drive samples any more: hold the distance
            return None
        ts = self._hist_t
        i = bisect.bisect_left(ts, t)
        if i == 0:
            return self._hist_d[0]
        t0, t1 = ts[i - 1], ts[i]
        d0, d1 = self._hist_d[i - 1], self._hist_d[i]
        return d0 + (d1 - d0) * (t - t0) / (t1 - t0) if t1 > t0 else d1

    def _aux_mean_at(self, t: float) -> Optional[float]:
        """The drive's mean measured aux power [W] up to the last drive sample at or before
        stamp t (None: none measured); the first measured value until time has passed."""
        if self._aux_first is None:
            return None
        i = bisect.bisect_right(self._hist_t, t) - 1
        if i < 0:
            return self._aux_first
        j, sec = self._hist_aux[i]
        return j / sec if sec > 0.0 else self._aux_first

    def calibration(self, t: float, c: float, sd: float, cycle: str) -> None:
        """The calibrated model's consumption on its reference drive, in stamp order."""
        if not math.isfinite(t):
            return self.reject('calibration_invalid', 'model_calibration with a non-finite stamp')
        if self._cals and t <= self._cals[-1][0]:
            if t >= self._cals[-1][0] - 1.0:
                return self.reject(
                    'calibration_stamp_not_increasing',
                    f'model_calibration stamp {t:.9f} after {self._cals[-1][0]:.9f}',
                )
            self._flush_ranges(final=True)  # the source restarted its time
            self._cals.clear()
        val = (c, sd, cycle)
        if not (math.isfinite(c) and c > 0.0 and math.isfinite(sd) and sd >= 0.0):
            val = None  # no consumption in it: the preset's stays (counted)
            self.count('calibration_without_consumption')
        self._cals.append((t, val))
        self._cal_last_t = t
        self.calibrations_received += 1
        self._flush_ranges()

    def _calibration_at(self, lim: float):
        """The consumption of the latest calibration stamped at or before ``lim`` (None: none
        yet, or it had none); older ones are dropped (the pending updates are in stamp order)."""
        q = self._cals
        while len(q) >= 2 and q[1][0] <= lim:
            q.popleft()
        return q[0][1] if q and q[0][0] <= lim else None

    @property
    def range_pending(self) -> int:
        """Range updates waiting for their distance or their calibration."""
        return len(self._pending)

    def flush_ranges_final(self) -> None:
        """Publish the waiting range updates with what has arrived (the end of the input,
        when every calibration the model published has been received)."""
        self._flush_ranges(final=True)

    def _flush_ranges(self, final: bool = False):
        """Publish the pending range updates whose inputs are known (``final``: all, with what
        has arrived: a reset, a time restart, the end of an in-process run)."""
        delay = self.values['calibration_delay_s']
        while self._pending:
            t, tag, out, energy_wh, wait_cal = self._pending[0]
            d = self._distance_at(t)
            if d is None:
                if not final:
                    return
                d = self.distance_m
            if (
                wait_cal
                and not final
                and self._cal_last_t <= t - delay
                and (self._t is None or self._t - t <= delay + CALIBRATION_STALL_S)
            ):
                return
            self._pending.popleft()
            model = (
                self._calibration_at(t - delay) if self.values['use_model_calibration'] else None
            )
            cap = out.capacity_ah if out.capacity_estimated else None
            r = self.range.update(
                t,
                d,
                energy_wh,
                out.soc,
                out.soc_variance,
                capacity_ah=cap,
                capacity_var_ah2=out.capacity_variance_ah2 if cap else 0.0,
                r0_scale=out.r0_scale,
                model=model,
                aux_power_w=self._aux_mean_at(t),
            )
            self.ranges_published += 1
            self.on_range(tag, r)

    def measurement(
        self,
        t: float,
        current: float,
        voltage: float,
        temperature_c: float,
        tag: Any = None,
        now: float = 0.0,
    ) -> None:
        """A measured pack sample (``current`` + = discharging) arrived at ``now``."""
        veh, p = self.vehicle, self.values
        if not math.isfinite(current):
            return self.reject(
                'measurement_invalid_current', f'measured current {current!r} is not finite'
            )
        if not (
            -(veh.max_charge_current_a + p['current_margin_a'])
            <= current
            <= veh.max_discharge_current_a + p['current_margin_a']
        ):
            return self.reject(
                'measurement_current_out_of_range',
                f'measured current {current:.6g} A is outside the pack limits',
            )
        if not math.isfinite(voltage):
            self.reject(
                'measurement_invalid_voltage',
                f'measured voltage {voltage!r} is not finite; predicting with the current only',
            )
            voltage = None  # predict with the current only
        elif not (
            veh.min_voltage_v - p['voltage_margin_v']
            <= voltage
            <= veh.max_voltage_v + p['voltage_margin_v']
        ):
            self.reject(
                'measurement_voltage_out_of_range',
                f'measured voltage {voltage:.6g} V is outside [{veh.min_voltage_v:g}, '
                f'{veh.max_voltage_v:g}] V +- {p["voltage_margin_v"]:g} V; predicting with '
                'the current only',
            )
            voltage = None
        temp = temperature_c if math.isfinite(temperature_c) else None
        if temp is not None:
            self.last_temp_c = temp
        last_meas = self.order.t_meas_seen
        verdict, steps = self.order.measurement(t, (current, voltage, tag, temp), now)
        if verdict == input_order.DUPLICATE:
            return self.reject('stamp_not_increasing', f'duplicate measurement stamp {t:.9f}')
        if verdict == input_order.NOT_INCREASING:
            return self.reject(
                'stamp_not_increasing',
                f'measurement stamp {t:.9f} before the previous one {last_meas:.9f}',
            )
        if verdict == input_order.LATE:
            return self.reject(
                'measurement_late',
                f'measurement stamp {t:.9f} arrived after the filter predicted to '
                f'{self._t:.9f} on the model current',
            )
        if verdict == input_order.RESTART:
            self.note(
                'warn',
                f'measurement time jumped back by {last_meas - t:.3f} s: restarting the time base',
            )
        self._run(steps)

    def model_current(self, t: float, current_a: float, tag: Any = None, now: float = 0.0):
        """A model-current sample (the fallback where measurements are missing)."""
        self._run(self.order.fallback(t, (current_a, tag), now))

    def poll(self, now: float) -> None:
        """The fallback samples due because the measurements have stopped (call periodically)."""
        self._run(self.order.poll(now))

    def _run(self, steps) -> None:
        max_gap = self.values['max_gap_s']
        for st in steps:
            gap = None if (self._t is None or st.restart) else st.t - self._t
            forward = gap is not None and gap > max_gap
            if st.restart or forward:
                if forward:  # not one prediction over the gap (issue 18 item 7)
                    self.note(
                        'warn',
                        f'stamp gap of {gap:.6g} s > max_gap_s {max_gap:g} s ({st.kind}): '
                        'restarting the time base (estimate kept)',
                    )
                elif st.kind == input_order.FALLBACK:
                    self.note(
                        'warn',
                        'model time jumped back while no measurement arrives: restarting the '
                        'time base',
                    )
                self._flush_ranges(final=True)
                self.time_resets += 1
                self.on_restart(st.kind)
            dt = 0.0 if (gap is None or forward) else gap
            if st.kind == input_order.MEASUREMENT:
                current, voltage, tag, temp = st.item
                self._step(st.t, dt, current, voltage, True, tag, temp)
            else:
                current, tag = st.item
                self._step(st.t, dt, current, None, False, tag)

    # -- the filter step -----------------------------------------------------------------------
    def _step(
        self,
        t: float,
        dt: float,
        current_a: float,
        voltage_v,
        measured: bool,
        tag,
        temperature_c: Optional[float] = None,
    ):
        if not self.before_step(t, temperature_c):
            return False
        out = self.ekf.step(
            dt, current_a, voltage_v, current_measured=measured, temperature_c=temperature_c
        )
        self._t = t
        power = current_a * voltage_v if (measured and voltage_v is not None) else None
        if power is not None:
            self.energy_wh += (
                0.5 * (power + self._last_power_w) * dt / 3600.0 if self.steps else 0.0
            )
            self._last_power_w = power
        self.steps += 1
        self.last = out
        if out.event != EVENT_NONE:
            kind = EVENT_KEYS.get(out.event, str(out.event))
            self.events[kind] = self.events.get(kind, 0) + 1
            self.last_event = (t, kind)
            if out.event != EVENT_DIVERGENCE:  # divergence: WARN through reinit_count
                self.note(
                    'info',
                    f'{EVENT_NAMES.get(out.event, kind)} at stamp {t:.3f}: SOC {out.soc:.4f} '
                    f'+- {3.0 * math.sqrt(max(out.soc_variance, 0.0)):.4f} (3 sigma)',
                )
        self.on_estimate(t, tag, out, current_a, voltage_v)
        if self.steps % self.values['range_every_n'] == 0 or self.steps == 1:
            wait_cal = self.values['use_model_calibration'] and self.calibration_expected()
            self._pending.append((t, tag, out, self.energy_wh, wait_cal))
            self._flush_ranges()
        self.after_step(t)
        return True
