"""filterpy's EKF object with its state held as lists by the float back-end of
:class:`~.soc_ekf.SocEkf`, or as the compiled step's own arrays (:mod:`.kernel`)."""

from __future__ import annotations

from typing import List

from filterpy.kalman import ExtendedKalmanFilter
import numpy as np

__all__ = ['_Kf']


class _Kf(ExtendedKalmanFilter):
    """filterpy's EKF whose state the fast back-end hands over as lists (:meth:`set_lists`,
    :meth:`lists`): ``x`` and ``P`` become arrays only when somebody reads them, so a step of
    the fast back-end costs no numpy round trip (it was ~7 % of an offline chain's time).  The
    arrays equal what ``np.array`` of the lists gave before (float64, x a column).  Handed-over
    lists are never changed afterwards; the filterpy back-end uses x and P as filterpy does.

    The compiled step (:mod:`.kernel`) works in place on arrays of its own (:meth:`work`): while
    it holds the state, reading ``x`` or ``P`` gives a copy that then is the state (changing it
    in place changes the filter, as with the other holders), and the next :meth:`work` copies
    it back."""

    _xl = None
    _Pl = None
    _xw = None  # the compiled step's arrays (x 1-D, P) ...
    _Pw = None
    _w_held = False  # ... and whether they hold the state

    def _release(self) -> None:
        if self._w_held:
            self._w_held = False
            self._xa = self._xw.reshape(len(self._xw), 1).copy()
            self._Pa = self._Pw.copy()

    @property
    def x(self):
        if self._w_held:
            self._release()
        xl = self._xl
        if xl is not None:
            self._xa = np.array(xl, dtype=float).reshape(len(xl), 1)
            self._xl = None
        return self._xa

    @x.setter
    def x(self, value):
        if self._w_held:
            self._release()
        self._xa = value
        self._xl = None

    @property
    def P(self):
        if self._w_held:
            self._release()
        Pl = self._Pl
        if Pl is not None:
            self._Pa = np.array(Pl, dtype=float)
            self._Pl = None
        return self._Pa

    @P.setter
    def P(self, value):
        if self._w_held:
            self._release()
        self._Pa = value
        self._Pl = None

    def set_lists(self, x: List[float], P: List[List[float]]) -> None:
        self._w_held = False
        self._xl = x
        self._Pl = P

    def lists(self):
        """(x, P) as lists (not to be changed in place)."""
        if self._w_held:
            return self._xw.tolist(), self._Pw.tolist()
        x = self._xl if self._xl is not None else self._xa[:, 0].tolist()
        P = self._Pl if self._Pl is not None else self._Pa.tolist()
        return x, P

    def work(self):
        """(x, P): the compiled step's arrays (x 1-D float64, P float64 n x n, C order), holding
        the state from now on; the state is copied in when another holder had it."""
        if not self._w_held:
            x, P = self.lists()
            n = len(x)
            if self._xw is None or len(self._xw) != n:
                self._xw = np.empty(n)
                self._Pw = np.empty((n, n))
            self._xw[:] = x
            self._Pw[:, :] = P
            self._xl = self._Pl = None
            self._w_held = True
        return self._xw, self._Pw
