"""The order in which the SOC filter takes its two inputs: measurements, and a fallback stream
used only where measurements are missing.

The EKF steps on the measured pack (``pack/battery_state``) and, where no measurement exists,
on the model's current (``powertrain_state``).  The two streams come through different paths
(the measurement one hop later: model -> pack simulator -> EKF, or another CAN frame), so in
separate processes a fallback sample regularly arrives seconds of stamp time before the
measurement with the same stamp (a player with 64 samples in flight at 10 Hz allows 6.4 s).
Deciding "measurements are missing" by stamp alone therefore stepped the filter ahead on the
fallback, and the late measurement then looked like time going backwards (issue 12: about a
thousand time-base restarts per UDDS run, SOC RMSE 0.0020 instead of 0.0000).

Rules (``timeout_s`` = the EKF's ``measurement_timeout_s``):

* Each stream is in stamp order by itself (one reliable publisher); only a stamp more than
  ``restart_back_s`` before the same stream's previous one is a restart of its time base.
  A sample of one stream that is late against the other is never one.
* Fallback samples wait in a buffer.  They are used only where the measurement stream has a
  gap of more than ``timeout_s`` of stamp time (counted from the last measurement, or from the
  first fallback sample when no measurement has come yet), and only once that gap is certain:
  a measurement after it has arrived (then the buffered samples inside the gap are stepped
  first, in stamp order), or no measurement has arrived for ``timeout_s`` of arrival time
  (``now``, a steady clock: the measurements have stopped, not merely lagged).
* A measurement whose stamp the filter has already passed (the fallback covered it while the
  measurements had stopped) is late: counted, not used, no restart.
* The buffer is bounded (``max_pending``): beyond it the oldest sample is used if it is
  eligible, else dropped.

No ROS here: the EKF node feeds stamps and arrival times, this module returns the steps to take.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any, Deque, List, Optional, Tuple

MEASUREMENT = 'measurement'
FALLBACK = 'fallback'

# verdicts of measurement()
OK = 'ok'
RESTART = 'restart'  # the measurement stream restarted its time base
DUPLICATE = 'duplicate'  # the same stamp as the previous measurement
NOT_INCREASING = 'not_increasing'  # before the previous measurement (less than restart_back_s)
LATE = 'late'  # after the previous measurement, but the fallback has already passed it


@dataclass
class Step:
    """One filter step: which input, its stamp [s], the caller's item; ``restart``: restart the
    time base before it (dt = 0)."""

    kind: str
    t: float
    item: Any
    restart: bool = False


class FallbackOrder:
    """Orders measurements and fallback samples by stamp (see the module doc)."""

    def __init__(self, timeout_s: float, restart_back_s: float = 1.0, max_pending: int = 20000):
        self.timeout_s = float(timeout_s)
        self.restart_back_s = float(restart_back_s)
        self.max_pending = int(max_pending)
        self.reset()

    def reset(self) -> None:
        self.t_step: Optional[float] = None  # stamp of the last step
        self.last_kind: Optional[str] = None
        self.t_meas: Optional[float] = None  # stamp of the last measurement stepped
        self.t_meas_seen: Optional[float] = None  # of the last measurement received
        self.t_fb_seen: Optional[float] = None  # of the last fallback sample received
        self.t_fb0: Optional[float] = None  # of the first fallback sample (base without meas.)
        self.meas_arrival: Optional[float] = None
        self.fb0_arrival: Optional[float] = None
        self.pending: Deque[Tuple[float, Any]] = deque()
        self.restarts = 0
        self.late = 0
        self.fallback_steps = 0

    # -- inputs ---------------------------------------------------------------------------------
    def measurement(self, t: float, item: Any, now: float) -> Tuple[str, List[Step]]:
        """A measurement stamped ``t`` arrived at ``now`` -> (verdict, steps to take)."""
        self.meas_arrival = now
        prev = self.t_meas_seen
        restart = prev is not None and t < prev - self.restart_back_s
        if prev is None or t > prev or restart:
            self.t_meas_seen = t
        if restart:
            self.restarts += 1
            self.pending.clear()  # of the old time base
            self.t_fb_seen = None
            self.t_fb0 = None
            return RESTART, [self._take(Step(MEASUREMENT, t, item, restart=True))]
        if self.t_step is not None:
            if t == self.t_meas and self.last_kind == MEASUREMENT:
                return DUPLICATE, []
            if self.t_meas is not None and t < self.t_meas:
                return NOT_INCREASING, []
            if t < self.t_step or (t == self.t_step and self.last_kind == MEASUREMENT):
                self.late += 1
                return LATE, []
        steps = self._fill(until=t)
        steps.append(self._take(Step(MEASUREMENT, t, item)))
        self._drop_until(t)
        return OK, steps

    def fallback(self, t: float, item: Any, now: float) -> List[Step]:
        """A fallback sample stamped ``t`` arrived at ``now`` -> the steps to take now."""
        steps: List[Step] = []
        if self.t_fb_seen is not None and t < self.t_fb_seen - self.restart_back_s:
            self.pending.clear()  # the fallback stream restarted its time base
            self.t_fb0 = None
            self.fb0_arrival = None
            if self._measurements_stopped(now) and self.t_step is not None:
                # nothing else drives the filter: the fallback restarts the time base
                self.restarts += 1
                self.t_fb_seen = t
                self.t_fb0, self.fb0_arrival = t, now
                self.t_meas = None
                return [self._take(Step(FALLBACK, t, item, restart=True))]
        self.t_fb_seen = t
        if self.t_fb0 is None:
            self.t_fb0, self.fb0_arrival = t, now
        if self.t_step is not None and t <= self.t_step:
            return steps
        self.pending.append((t, item))
        while len(self.pending) > self.max_pending:
            tb, it = self.pending.popleft()
            if self._eligible(tb) and (self.t_step is None or tb > self.t_step):
                steps.append(self._take(Step(FALLBACK, tb, it)))
        steps += self.poll(now)
        return steps

    def poll(self, now: float) -> List[Step]:
        """The fallback samples to use now because the measurements have stopped (call it
        periodically too: the fallback stream may stop as well)."""
        if not self._measurements_stopped(now) or not self.pending:
            return []
        if not self._eligible(self.pending[-1][0]):
            return []  # none is (the stamps increase): wait until the stamp gap is long enough
        steps = []
        while self.pending:
            tb, it = self.pending.popleft()
            if (self.t_step is None or tb > self.t_step) and self._eligible(tb):
                steps.append(self._take(Step(FALLBACK, tb, it)))
        return steps

    # -- internals ------------------------------------------------------------------------------
    def _base(self) -> Optional[float]:
        return self.t_meas if self.t_meas is not None else self.t_fb0

    def _eligible(self, tb: float) -> bool:
        base = self._base()
        return base is not None and tb - base > self.timeout_s

    def _measurements_stopped(self, now: float) -> bool:
        last = self.meas_arrival if self.meas_arrival is not None else self.fb0_arrival
        return last is not None and now - last > self.timeout_s

    def _fill(self, until: float) -> List[Step]:
        """The buffered fallback samples inside the measurement gap that ends at ``until``."""
        steps = []
        while self.pending and self.pending[0][0] < until:
            tb, it = self.pending.popleft()
            if self.t_step is not None and tb <= self.t_step:
                continue
            if self._eligible(tb):
                steps.append(self._take(Step(FALLBACK, tb, it)))
        return steps

    def _drop_until(self, t: float) -> None:
        while self.pending and self.pending[0][0] <= t:
            self.pending.popleft()

    def _take(self, step: Step) -> Step:
        self.t_step = step.t
        self.last_kind = step.kind
        if step.kind == MEASUREMENT:
            self.t_meas = step.t
        else:
            self.fallback_steps += 1
        return step
