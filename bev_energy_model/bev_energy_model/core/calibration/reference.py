"""The calibrated model's consumption on a reference drive (:class:`ReferenceConsumption`): what
a range estimator blends with the measured history of the drive.

The range ahead is hundreds of kilometres of unknown road, so the model is asked for its
consumption on a reference drive with the drive's *persistent* corrections: the road-load factors
and the steady unlogged draw, not the start-up transients (they have decayed long before the
range is used up) and no height error (a hill behind is no hill ahead).  The aux draw ahead is
the one the caller believes now (the logged aux power lately) plus the calibration's steady
unlogged draw.

Which reference: the road load per km of a shipped cycle (``udds`` by default), and the aux draw
per km at *this drive's* pace when the caller gives it (``OnlineCalibration.pace_s_per_km``: its
time per km so far, stops included, charging stops not, with the cycle's pace counted as 10 km
of driving).  The aux energy per km is the aux power times the time per km, so it depends on the
pace first of all - a 3 kW heater costs 95 Wh/km at UDDS's 31 km/h and 40 Wh/km at 75 km/h - and
the pace is what the drive so far shows best once it has gone some way; the road load per km
depends on the speed profile far less.  Measured on the fit trips (validate/validate_online.py
--part reference: the rest of each trip's Wh/km from 5/10/20/40/60 % of it), rms error 104/64/
31/10/20 % with the drive's own pace (from its first km), 33/31/27/13/19 % with the 10 km prior,
29/27/27/18/23 % with the cycle's pace alone (the drive's pace pays from ~40 % on; its first
kilometres - a jam, a slow start - overstate the aux per km ahead); the calibrated model of the
drive so far (grade removed, 5 or 15 km forgetting or none) 83-88 % over all: the rest of a
trip is cheaper per km than its first part on most trips, so the drive's own speed profile
carries its early part forward.

The prediction is linear in the corrections, about the preset::

    E = E0 + J_roll (r - 1) + J_aero (a - 1) + J_mass (m - 1) + T_free (aux_ahead + aux_w)

with ``E0`` the preset's chain on the reference drive without any aux draw, ``J`` the chain's
sensitivities (the calibration's own regressors: ``g F v dt`` summed over the drive) and
``T_free`` the time the battery power follows the aux draw (per km: the drive's time per km when
given); so one reference run per vehicle and cycle serves every calibration (a dot product per
update, not a model run).  Its variance is
``J P J^T`` over (rolling, aero, aux_w, mass) of the calibration's covariance (the correlation of
rolling and aero, which constant speed cannot separate, is what keeps it small).  The linearisation
is the calibrated chain within 0.3 % for corrections of 30 % (tests/core/test_calibration.py).
"""

from __future__ import annotations

from functools import lru_cache
import math
from typing import Optional, Tuple

import numpy as np

from ..vehicle import VehicleParams
from .chain import BATTERY_LIMIT_BITS, ChainGain

__all__ = ['ReferenceConsumption', 'reference_consumption_model']

#: the states the persistent prediction uses (the level states)
_LEVEL = ('rolling', 'aero', 'aux_w', 'mass')


class ReferenceConsumption:
    """Linear prediction of the calibrated model's terminal energy per km on a reference drive
    (see the module doc).  ``vehicle``: the preset the calibration is relative to."""

    def __init__(
        self, vehicle: VehicleParams, cycle: str = 'udds', rate_hz: float = 10.0, soc0: float = 0.8
    ):
        from ..cycles import load_cycle, resample
        from ..model import simulate

        c = resample(load_cycle(cycle), rate_hz)
        res = simulate(
            vehicle, c.time_s, c.speed_mps, aux_power_w=np.zeros(len(c.time_s)), soc0=soc0
        )
        g = ChainGain(vehicle).v(
            res.motor_speed_radps,
            res.motor_torque_nm,
            res.wheel_power_demand_w,
            res.mode,
            res.limits,
        )
        dt = res.dt_s
        gvd = g * res.wheel_speed_radps * vehicle.wheel_radius_m * dt
        free = (res.limits & BATTERY_LIMIT_BITS) == 0
        self.cycle = cycle
        self.vehicle_name = vehicle.name
        self.e0_j = float(np.dot(res.battery_power_w, dt))
        self.j = {
            'rolling': float(np.dot(gvd, res.rolling_force_n)),
            'aero': float(np.dot(gvd, res.aero_force_n)),
            'aux_w': float(np.sum(dt[free])),
            'mass': float(np.dot(gvd, res.inertia_force_n + res.grade_force_n)),
        }
        self.distance_km = float(res.distance_m[-1]) / 1000.0
        self.duration_s = float(res.time_s[-1] - res.time_s[0])
        self.s_per_km = self.duration_s / self.distance_km  # the cycle's pace

    def __call__(
        self, calibration, aux_ahead_w: float, s_per_km: Optional[float] = None
    ) -> Tuple[float, float]:
        """(consumption [Wh/km], its 1 sigma [Wh/km]) of the calibrated model on the reference
        drive with ``aux_ahead_w`` [W] of logged aux draw ahead; ``calibration``: a
        :class:`~.snapshot.Calibration` (or None: the preset as it is); ``s_per_km``: the
        drive's pace [s/km] for the aux part (None: the cycle's)."""
        km = self.distance_km
        j = dict(self.j)
        if s_per_km is not None and math.isfinite(s_per_km) and s_per_km > 0:
            j['aux_w'] = float(s_per_km) * km  # the aux draw per km at the drive's pace
        e = self.e0_j + j['aux_w'] * max(float(aux_ahead_w), 0.0)
        if calibration is None:
            return e / 3600.0 / km, 0.0
        vals = calibration.values
        ref = {'rolling': 1.0, 'aero': 1.0, 'mass': 1.0, 'aux_w': 0.0}
        names = [n for n in _LEVEL if n in vals]
        jv = np.array([j[n] for n in names])
        e += float(sum(j[n] * (vals[n] - ref[n]) for n in names))
        ix = [calibration.names.index(n) for n in names]
        cov = calibration.cov()[np.ix_(ix, ix)]
        var = float(jv @ cov @ jv)
        return e / 3600.0 / km, math.sqrt(max(var, 0.0)) / 3600.0 / km


@lru_cache(maxsize=16)
def reference_consumption_model(
    vehicle: VehicleParams, cycle: str = 'udds', rate_hz: float = 10.0
) -> ReferenceConsumption:
    """:class:`ReferenceConsumption` cached per (vehicle, cycle, rate) (one model run each)."""
    return ReferenceConsumption(vehicle, cycle, rate_hz)
