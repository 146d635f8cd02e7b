"""The calibration on two live streams (:class:`OnlineCalibration`): the model's samples and the
measured pack, matched by stamp, and the calibrated chain that follows the estimate.

A node gets the drive samples (through the reference model: one :class:`StepResult` per sample)
and the measured pack power ``V*I`` on two topics, in whatever order its callbacks run.  The
estimator must see the same (sample, measurement) pairs whatever that order:

* model rows wait in a queue until the measurement stream has reached their stamp (a measurement
  at or after it has arrived; measurements arrive in stamp order, so everything before it is
  known): the measured power at the row's stamp is the measurement with that stamp, or the linear
  interpolation of the two around it when they are at most ``max_gap_s`` apart (an asynchronous
  CAN bridge), else none;
* a row waits at most ``wait_s`` of stamp time (the newest row's stamp minus its own): then the
  measurement stream is taken to be absent for it (no measurement), so a drive without pack
  measurements costs a bounded queue;
* a measurement with a stamp at or before the previous one's is dropped (counted).

The estimate is applied with a delay: the calibrated chain at stamp ``t`` uses the latest
snapshot whose window ended at or before ``t - delay_s``.  Rows are matched as soon as the
measurement at their stamp is there, so with the two streams less than ``delay_s`` apart (a
replay interleaves them within a flow-control window, a car's bus within milliseconds) which
snapshot a sample uses does not depend on callback order; when the measurements lag by more,
``behind`` counts the samples that may have used an older snapshot.

The calibrated chain (:meth:`OnlineCalibration.calibrated_step`) is a second
:class:`~..model.StreamingModel` that starts as the preset and, at each new snapshot,
continues with the calibrated parameter set (``StreamingModel.set_vehicle``: SOC, RC voltage,
distance and totals kept): warm road load times the factors, with the cold-start excess of the
rolling force now folded in (piecewise constant per window: it decays over kilometres, a window
is at most a few hundred metres), and the unlogged draw added to the aux power per sample (its
start-up part decaying in time).

Each snapshot also carries the calibrated model's consumption on a reference drive
(:class:`~.reference.ReferenceConsumption`: the cycle's road load per km, the aux draw of late -
the reference model's aux power, exponentially averaged over ``aux_time_s`` - at the drive's own
pace: its time per km since the start, with the reference cycle's pace counted as
``pace_prior_m`` of driving), for a range estimator.  The prior keeps the first kilometres from
setting the pace alone: TripA08 crawls ~400 m in a 10-minute jam after its first 680 m, and
the pace taken from its first kilometre as it was (the drive's own from 1 km on: 730 s/km)
raised the model's Wh/km from 132 to 350 and dropped the range from 133 to 50 km at that
kilometre (now: 112 -> 107 km through the jam).  Chosen on the fit trips
(``validate_online.py --part reference``): the rms error of the rest of the trip's Wh/km over
their 5/10/20/40/60 % checkpoints is 57 % with the drive's own pace from 1 km on,
37 / 30 / 26 / 25 / 25 % with a prior of 1 / 3 / 10 / 20 / 50 km and 25 % with the cycle's
pace alone; 10 km is the shortest prior within a point of the lowest, and
keeps most of what the drive's pace tells at 40 % (rms 13 %, the cycle's 18 %).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import math
from typing import Any, Deque, List, Optional, Tuple

from ..model import StreamingModel
from ..vehicle import VehicleParams
from .chain import calibrated_vehicle
from .config import CalibrationConfig
from .estimator import LoadCalibrator
from .reference import reference_consumption_model
from .snapshot import Calibration

__all__ = ['OnlineCalibration', 'WindowResult']


@dataclass(frozen=True)
class WindowResult:
    """A window closed: at the row with stamp ``time_s`` (and the caller's ``tag`` of that row,
    e.g. its message header), the snapshot and the reference consumption [Wh/km] with its 1
    sigma."""

    time_s: float
    tag: Any
    calibration: Calibration
    consumption_wh_per_km: float
    consumption_std_wh_per_km: float
    reference_cycle: str


class OnlineCalibration:
    """See the module doc.  ``vehicle``: the preset (the reference model's); ``soc0``: the
    calibrated chain's start SOC (None = the preset's)."""

    def __init__(
        self,
        vehicle: VehicleParams,
        config: Optional[CalibrationConfig] = None,
        delay_s: float = 20.0,
        max_gap_s: float = 1.0,
        wait_s: float = 30.0,
        reference_cycle: str = 'udds',
        aux_time_s: float = 300.0,
        soc0: Optional[float] = None,
        pace_prior_m: float = 10000.0,
    ):
        if not (delay_s >= 0 and max_gap_s > 0 and wait_s > 0 and aux_time_s > 0):
            raise ValueError('OnlineCalibration: delay_s >= 0, max_gap_s, wait_s, aux_time_s > 0')
        if not pace_prior_m >= 0:
            raise ValueError('OnlineCalibration: pace_prior_m >= 0')
        self.vehicle = vehicle
        self.estimator = LoadCalibrator(vehicle, config)
        self.delay_s = float(delay_s)
        self.max_gap_s = float(max_gap_s)
        self.wait_s = float(wait_s)
        self.aux_time_s = float(aux_time_s)
        self.pace_prior_m = float(pace_prior_m)
        self.reference = reference_consumption_model(vehicle, reference_cycle)
        self.model = StreamingModel(vehicle, soc0=soc0)
        self.out_of_order = 0
        self.late = 0
        self.behind = 0
        self.unmatched = 0
        self.matched = 0
        self.windows = 0
        self._clear()

    def _clear(self) -> None:
        self._rows: Deque[Tuple[float, Any, Any]] = deque()
        self._meas: Deque[Tuple[float, float]] = deque()
        self._fed_t = -math.inf
        self._queue: Deque[Tuple[float, Calibration]] = deque()
        self.current: Optional[Calibration] = None  # the snapshot the calibrated chain uses
        self._current_t = -math.inf
        self._applied: Optional[Calibration] = None
        self._aux_ema: Optional[float] = None
        self._pace_t = 0.0  # time and distance driven since the start (the drive's pace)
        self._pace_d = 0.0

    def reset(self, soc0: Optional[float] = None) -> None:
        """A new drive (reset, time jump): estimator back to the prior, queues emptied, the
        calibrated chain back to the preset at ``soc0``."""
        self.estimator.reset()
        self.model.set_vehicle(self.vehicle)
        self.model.reset(soc0)
        self._clear()

    def clear_measurements(self) -> None:
        """The measurement stream restarted its time (a looped bag, sim time reset): forget the
        measurements queued so far (the rows wait for the new ones)."""
        self._meas.clear()

    @property
    def pace_s_per_km(self) -> Optional[float]:
        """The drive's time per km [s/km] for the aux draw ahead: its time per km since the
        start (charging stops left out) with the reference cycle's pace counted as
        ``pace_prior_m`` of driving (see the module doc); ``pace_prior_m`` 0: the drive's own,
        None before it has moved."""
        L = self.pace_prior_m
        d = self._pace_d
        if L <= 0.0 and d <= 0.0:
            return None
        return (self._pace_t + self.reference.s_per_km * L / 1000.0) / ((d + L) / 1000.0)

    @property
    def pending(self) -> int:
        """Model rows waiting for the measurement at their stamp."""
        return len(self._rows)

    # -- the two streams ---------------------------------------------------------------------
    def add_measurement(self, time_s: float, power_w: Optional[float]) -> List[WindowResult]:
        """The measured terminal power ``V*I`` [W, + = discharge] at ``time_s`` (None/NaN:
        a sample without a usable value).  Returns the windows it closed."""
        t = float(time_s)
        if self._meas and t <= self._meas[-1][0]:
            self.out_of_order += 1
            return []
        if t <= self._fed_t:
            self.late += 1  # the rows up to it went on without it; it still brackets later ones
        p = math.nan if power_w is None else float(power_w)
        self._meas.append((t, p))
        return self._match()

    def add_row(self, time_s: float, row, tag: Any = None) -> List[WindowResult]:
        """The reference model's row (StepResult) of the sample at ``time_s``; ``tag`` comes
        back with a window that closes at this row.  Returns the windows closed."""
        self._rows.append((float(time_s), row, tag))
        return self._match()

    def _advance(self, row, charging: bool = False) -> None:
        """The pace and the aux draw's average up to ``row``, the row being consumed: counted
        as rows are matched, not as they arrive, so that a window's values do not depend on
        how far the model stream ran ahead of the measurements (callback order).  A charging
        stop is not part of the drive's pace."""
        dt = row.dt_s
        if dt > 0.0 and not charging:
            self._pace_t += dt
            self._pace_d += row.wheel_speed_radps * self.vehicle.wheel_radius_m * dt
            a = row.aux_power_w
            if self._aux_ema is None:
                self._aux_ema = a
            else:
                self._aux_ema += (1.0 - math.exp(-dt / self.aux_time_s)) * (a - self._aux_ema)

    def _match(self) -> List[WindowResult]:
        out: List[WindowResult] = []
        rows, meas = self._rows, self._meas
        while rows:
            t, row, tag = rows[0]
            while len(meas) >= 2 and meas[1][0] <= t:
                meas.popleft()
            if meas and meas[-1][0] >= t:
                t0, p0 = meas[0]
                if t0 == t:
                    p = p0
                elif t0 < t and meas[1][0] - t0 <= self.max_gap_s:
                    t1, p1 = meas[1]
                    p = p0 + (p1 - p0) * (t - t0) / (t1 - t0)
                else:
                    p = None
            elif rows[-1][0] - t > self.wait_s:
                p = None
            else:
                break
            rows.popleft()
            self._fed_t = t
            self._advance(row, self.estimator.is_charging(row, p))
            if p is None or not math.isfinite(p):
                self.unmatched += 1
            else:
                self.matched += 1
            if self.estimator.step(row, p):
                out.append(self._window(t, tag))
        return out

    def _window(self, t: float, tag) -> WindowResult:
        snap = self.estimator.calibration()
        aux = self._aux_ema if self._aux_ema is not None else self.vehicle.aux_power_w
        c, sd = self.reference(snap, aux, self.pace_s_per_km)
        self._queue.append((t, snap))
        self.windows += 1
        return WindowResult(t, tag, snap, c, sd, self.reference.cycle)

    # -- the calibrated chain ----------------------------------------------------------------
    def effective(self, time_s: float) -> Optional[Calibration]:
        """The snapshot for a sample at ``time_s``: the latest whose window ended at or before
        ``time_s - delay_s`` (None before the first)."""
        lim = float(time_s) - self.delay_s
        q = self._queue
        while q and q[0][0] <= lim:
            self._current_t, self.current = q.popleft()
        if self.matched and self._fed_t < lim:
            self.behind += 1  # the measurements lag: a snapshot may still be on its way
        return self.current

    def calibrated_step(self, time_s, speed_mps, grade_rad=0.0, aux_power_w=None, distance_m=None):
        """One step of the calibrated chain with the snapshot :meth:`effective` gives (the
        preset until the first); ``aux_power_w`` None = the preset's aux power; ``distance_m``:
        the distance driven since the start (the cold-start excess), default the chain's own."""
        snap = self.effective(time_s)
        m = self.model
        aux = self.vehicle.aux_power_w if aux_power_w is None else float(aux_power_w)
        if snap is not None:
            if snap is not self._applied:
                d = m.distance_m if distance_m is None else float(distance_m)
                cold = snap.rolling_cold_factor(d - snap.distance_since_start_m)
                m.set_vehicle(
                    calibrated_vehicle(self.vehicle, snap.rolling + cold, snap.aero, snap.mass)
                )
                self._applied = snap
            aux = max(aux + snap.aux_offset_w(float(time_s) - self._current_t), 0.0)
        return m.step(time_s, speed_mps, grade_rad, aux)
