"""filterpy's EKF object with its state held as lists by the fast back-end of
:class:`~.soc_ekf.SocEkf` (moved out of soc_ekf.py unchanged)."""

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
    lists are never changed afterwards; the filterpy back-end uses x and P as filterpy does."""

    _xl = None
    _Pl = None

    @property
    def x(self):
        xl = self._xl
        if xl is not None:
            self._xa = np.array(xl, dtype=float).reshape(len(xl), 1)
            self._xl = None
        return self._xa

    @x.setter
    def x(self, value):
        self._xa = value
        self._xl = None

    @property
    def P(self):
        Pl = self._Pl
        if Pl is not None:
            self._Pa = np.array(Pl, dtype=float)
            self._Pl = None
        return self._Pa

    @P.setter
    def P(self, value):
        self._Pa = value
        self._Pl = None

    def set_lists(self, x: List[float], P: List[List[float]]) -> None:
        self._xl = x
        self._Pl = P

    def lists(self):
        """(x, P) as lists (not to be changed in place)."""
        x = self._xl if self._xl is not None else self._xa[:, 0].tolist()
        P = self._Pl if self._Pl is not None else self._Pa.tolist()
        return x, P
