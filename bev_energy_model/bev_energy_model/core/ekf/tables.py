"""Box-smoothed battery tables with their exact derivative (for the EKF's h(x) and H).

An EKF needs the measurement function and its Jacobian to agree: if H uses a slope that is not
the derivative of the h(x) the filter evaluates, corrections "under-" or "over-deliver" and
repeated ones walk the state along the table; with a model-error state (a voltage offset the
filter may trade against the SOC) nothing pulls it back.  Measured on the TUM fit trips with the
voltage wander treated as white noise (validate/validate_ekf.py --part designs, C vs K): TripA03
RMSE 1.25 -> 2.36 points, TripA06 1.13 -> 1.89 with the raw table and a +-0.02 secant slope.
So the filter evaluates the *box-smoothed* table

    S(s) = 1/(2h) * integral_{s-h}^{s+h} f(u) du

of each piecewise-linear table f (edges held), whose derivative is exactly the secant
(f(s+h) - f(s-h)) / 2h the filter already used for a smooth Jacobian.  S is piecewise quadratic
between the breakpoints x_i +- h; on the union grid of all tables' such breakpoints it is
evaluated exactly as ``S_j + dx_j * (d_j w + (d_{j+1} - d_j) w^2 / 2)`` (w: weight in the
segment, d: the secant slope, itself piecewise linear there).  The smoothing changes a table by
at most |slope change| * h / 4 at a breakpoint (the bmw_i3_2014 OCV: < 0.25 V at h = 0.02).
"""

from __future__ import annotations

from bisect import bisect_right
from typing import List, Sequence, Tuple

__all__ = ['SmoothedTables']


def _integral(xs: List[float], ys: List[float]):
    """F(s) = integral of the edge-held piecewise-linear table from xs[0] - 1 to s."""
    xe = [xs[0] - 1.0] + xs + [xs[-1] + 1.0]
    ye = [ys[0]] + ys + [ys[-1]]
    Fe = [0.0]
    for i in range(len(xe) - 1):
        Fe.append(Fe[-1] + 0.5 * (ye[i] + ye[i + 1]) * (xe[i + 1] - xe[i]))

    def F(s: float) -> float:
        if s <= xe[0]:
            return ye[0] * (s - xe[0])
        if s >= xe[-1]:
            return Fe[-1] + ye[-1] * (s - xe[-1])
        i = bisect_right(xe, s) - 1
        u = s - xe[i]
        sl = (ye[i + 1] - ye[i]) / (xe[i + 1] - xe[i])
        return Fe[i] + ye[i] * u + 0.5 * sl * u * u

    return F


def _pwl(xs: List[float], ys: List[float]):
    def f(s: float) -> float:
        if s <= xs[0]:
            return ys[0]
        if s >= xs[-1]:
            return ys[-1]
        i = bisect_right(xs, s) - 1
        return ys[i] + (ys[i + 1] - ys[i]) * (s - xs[i]) / (xs[i + 1] - xs[i])

    return f


class SmoothedTables:
    """Several tables f_k(s), box-smoothed over +-h, on one grid: ``index(s)`` once, then
    ``value(k, i, w)`` and ``slope(k, i, w)`` per table."""

    __slots__ = ('grid', 'n', 'val', 'der', 'dx', 'h')

    def __init__(self, tables: Sequence[Tuple[Sequence[float], Sequence[float]]], h: float):
        if not h > 0:
            raise ValueError('smoothing half width h must be > 0')
        self.h = float(h)
        pts = set()
        raw = []
        for x, y in tables:
            xs = [float(v) for v in x]
            ys = [float(v) for v in y]
            if len(xs) != len(ys) or not xs:
                raise ValueError('table x and y must have the same non-zero length')
            if any(not b > a for a, b in zip(xs, xs[1:])):
                raise ValueError('table x must be strictly increasing')
            raw.append((xs, ys))
            for v in xs:
                pts.update((v - h, v, v + h))
        grid = sorted(pts)
        self.grid = grid
        self.n = len(grid)
        self.dx = [b - a for a, b in zip(grid, grid[1:])] or [0.0]
        self.val = []
        self.der = []
        for xs, ys in raw:
            F = _integral(xs, ys)
            f = _pwl(xs, ys)
            self.val.append([(F(g + h) - F(g - h)) / (2.0 * h) for g in grid])
            self.der.append([(f(g + h) - f(g - h)) / (2.0 * h) for g in grid])

    def index(self, s: float) -> Tuple[int, float]:
        """Segment and weight in [0, 1] (clipped: outside the grid the end value is held and the
        slope there - 0 beyond a held table edge - is used)."""
        g = self.grid
        if self.n == 1:
            return 0, 0.0
        i = bisect_right(g, s) - 1
        if i < 0:
            return 0, 0.0
        if i > self.n - 2:
            return self.n - 2, 1.0
        return i, (s - g[i]) / self.dx[i]

    def value(self, k: int, i: int, w: float) -> float:
        v = self.val[k]
        if self.n == 1:
            return v[0]
        d = self.der[k]
        d0 = d[i]
        return v[i] + self.dx[i] * w * (d0 + 0.5 * (d[i + 1] - d0) * w)

    def slope(self, k: int, i: int, w: float) -> float:
        d = self.der[k]
        if self.n == 1:
            return d[0]
        return d[i] + w * (d[i + 1] - d[i])

    def __call__(self, k: int, s: float) -> float:
        i, w = self.index(s)
        return self.value(k, i, w)
