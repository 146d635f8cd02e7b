"""The energy side of the range estimate (pure Python, no ROS): the integrals over the OCV and
resistance tables that turn a SOC into remaining energy, and the reference-cycle consumption.

* :class:`_OcvIntegral`: ``G(s) = integral_0^s OCV(u) du``, exact for the piecewise-linear OCV
  table (trapezoids on its breakpoints), so ``E = eta * Q * (G(soc) - G(min_soc))``
  (:func:`usable_energy_wh`);
* :class:`_LossIntegral`: ``H(s) = integral_0^s R(u) / OCV(u) du`` for the battery-loss model
  of :class:`~.range_estimator.RangeEstimator` (terminal energy per Ah falls as R rises at low
  SOC);
* :func:`reference_consumption`: Wh/km of :func:`~.model.simulate` on a shipped cycle, cached
  per (vehicle, cycle, SOC0).

Split from range_estimator.py (which re-exports ``usable_energy_wh`` and
``reference_consumption``) so that the streaming estimator reads on its own.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Optional, Tuple

import numpy as np

from .tables import Table1D
from .vehicle import VehicleParams

__all__ = ['usable_energy_wh', 'reference_consumption']


class _OcvIntegral:
    """G(s) = integral_0^s OCV(u) du of a piecewise-linear table (held outside), exact."""

    def __init__(self, soc, ocv):
        self.t = Table1D(soc, ocv)
        x = self.t.x
        y = self.t.y
        self.cum = [0.0]
        for i in range(len(x) - 1):
            self.cum.append(self.cum[-1] + 0.5 * (y[i] + y[i + 1]) * (x[i + 1] - x[i]))

    def __call__(self, s: float) -> float:
        x = self.t.x
        y = self.t.y
        if s <= x[0]:
            return y[0] * (s - x[0])  # constant (held) below the table
        if s >= x[-1]:
            return self.cum[-1] + y[-1] * (s - x[-1])
        i, w = self.t.index(s)
        v = self.t.at(i, w)
        return self.cum[i] + 0.5 * (y[i] + v) * (s - x[i])


def usable_energy_wh(
    vehicle: VehicleParams,
    soc: float,
    min_soc: float,
    capacity_ah: Optional[float] = None,
    efficiency: float = 1.0,
) -> float:
    """eta * Q * integral_{min_soc}^{soc} OCV ds [Wh], 0 when soc <= min_soc."""
    g = _OcvIntegral(vehicle.ocv_soc, vehicle.ocv_v)
    q = vehicle.capacity_ah if capacity_ah is None else capacity_ah
    return max(0.0, efficiency * q * (g(soc) - g(min_soc)))


@lru_cache(maxsize=32)
def reference_consumption(
    vehicle: VehicleParams, cycle: str = 'udds', soc0: float = 0.8
) -> Tuple[float, float]:
    """(terminal battery energy per km [Wh/km], terminal/internal energy ratio) of
    ``simulate`` on the shipped ``cycle`` at 10 Hz; cached per (vehicle, cycle, soc0)."""
    from .cycles import load_cycle, resample
    from .model import simulate

    c = resample(load_cycle(cycle), 10.0)
    r = simulate(vehicle, c.time_s, c.speed_mps, soc0=soc0)
    dt = r.dt_s
    e_term = float(np.sum(r.battery_power_w * dt))
    e_int = float(np.sum(r.battery_internal_power_w * dt))
    km = float(r.distance_m[-1]) / 1000.0
    return e_term / 3600.0 / km, (e_term / e_int if e_int > 0 else 1.0)


@lru_cache(maxsize=8)
def reference_pace_s_per_km(cycle: str = 'udds') -> float:
    """Time per km of the shipped ``cycle`` [s/km] (UDDS: 1,369 s over 11.99 km, 114 s/km)."""
    from .cycles import load_cycle

    c = load_cycle(cycle)
    t = np.asarray(c.time_s, dtype=float)
    v = np.asarray(c.speed_mps, dtype=float)
    km = float(np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(t))) / 1000.0
    return float(t[-1] - t[0]) / km


class _LossIntegral:
    """H(s) = integral_0^s R(u) / OCV(u) du on a fine grid (trapezoids, linear in between), for
    R = R0_discharge(SOC) table and for a constant R1 separately [1/A]."""

    def __init__(self, vehicle: VehicleParams, step: float = 0.005):
        ocv = Table1D(vehicle.ocv_soc, vehicle.ocv_v)
        r0 = Table1D(vehicle.r_dchg_soc, vehicle.r_dchg_ohm)
        n = int(round(1.0 / step))
        self.s = [i / n for i in range(n + 1)]
        f0 = [r0(s) / ocv(s) for s in self.s]
        f1 = [float(vehicle.rc_r1_ohm) / ocv(s) for s in self.s]
        self.h0 = [0.0]
        self.h1 = [0.0]
        for i in range(n):
            self.h0.append(self.h0[-1] + 0.5 * (f0[i] + f0[i + 1]) / n)
            self.h1.append(self.h1[-1] + 0.5 * (f1[i] + f1[i + 1]) / n)
        self._t0 = Table1D(self.s, self.h0)
        self._t1 = Table1D(self.s, self.h1)

    def __call__(self, s: float, r0_scale: float = 1.0) -> float:
        s = 0.0 if s < 0.0 else (1.0 if s > 1.0 else s)
        return r0_scale * self._t0(s) + self._t1(s)
