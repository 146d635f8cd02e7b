"""A drive as the forecast reads it (:class:`TripData`: the logged speed, grade, pack, SoC,
HVAC and temperatures of a TUM trip or a bag), the HVAC draw the forecast believes ahead
(:class:`HvacBelief`) and the time-constant average they use (:func:`ema`).  No ROS;
:mod:`.forecast` re-exports them."""

from __future__ import annotations

from dataclasses import dataclass, fields
import math
from typing import Optional, Tuple

import numpy as np


@dataclass(frozen=True, eq=False)
class TripData:
    """A logged drive as the online chain sees it (one row per sample, SI units).

    ``aux_power_w``: the aux power input of the model (logged HVAC + LV base load, as
    ``bev import-tum`` writes it into ``DriveSample.aux_power_w``); ``hvac_power_w``: the logged
    HVAC part alone (``vehicle/hvac_power``).  ``bms_soc``: the BMS's reported SoC [0..1] (NaN =
    none): what a check compares with, and the SOC a forecast starts from at a checkpoint
    (``core.forecast``, "SOC basis"; never a reading after the checkpoint).
    """

    name: str
    time_s: np.ndarray
    speed_mps: np.ndarray
    grade_rad: np.ndarray
    aux_power_w: np.ndarray
    hvac_power_w: np.ndarray
    pack_voltage_v: np.ndarray
    pack_current_a: np.ndarray  # + = discharging
    battery_temperature_c: np.ndarray
    ambient_temperature_c: np.ndarray
    bms_soc: np.ndarray

    def __post_init__(self):
        n = len(self.time_s)
        for f in (
            'speed_mps',
            'grade_rad',
            'aux_power_w',
            'hvac_power_w',
            'pack_voltage_v',
            'pack_current_a',
            'battery_temperature_c',
            'ambient_temperature_c',
            'bms_soc',
        ):
            a = np.asarray(getattr(self, f), dtype=float)
            if a.shape != (n,):
                raise ValueError(f'TripData.{f} must have one value per sample ({n})')
            object.__setattr__(self, f, a)
        t = np.asarray(self.time_s, dtype=float)
        object.__setattr__(self, 'time_s', t)
        if n < 2 or not np.all(np.isfinite(t)) or not np.all(np.diff(t) > 0):
            raise ValueError('TripData.time_s must be finite, strictly increasing, >= 2 samples')
        for f in ('speed_mps', 'grade_rad', 'aux_power_w'):
            if not np.all(np.isfinite(getattr(self, f))):
                raise ValueError(f'TripData.{f} must be finite')
        if np.any(self.speed_mps < 0):
            raise ValueError('TripData.speed_mps must be >= 0')

    def __len__(self) -> int:
        return int(self.time_s.size)

    def model_accepted(self, limits=None) -> Tuple[TripData, int]:
        """The drive as the model node models it: without the samples its input rules reject
        (``core.inputs.accepted_mask`` with ``limits``, default the node's defaults; e.g.
        TripB02's speed signal drops twice within 0.1 s, and the ~7 samples after each drop are
        rejected as accel_too_large), and how many were left out.  ``self`` when none is."""
        from .inputs import DEFAULT_LIMITS, accepted_mask

        lim = DEFAULT_LIMITS if limits is None else limits
        ok = accepted_mask(lim, self.time_s, self.speed_mps, self.grade_rad, self.aux_power_w)
        dropped = int(ok.size - np.count_nonzero(ok))
        if not dropped:
            return self, 0
        if np.count_nonzero(ok) < 2:
            raise ValueError(f'{self.name}: fewer than 2 samples the model accepts')
        kw = {f.name: getattr(self, f.name) for f in fields(self)}
        for name, a in kw.items():
            if isinstance(a, np.ndarray):
                kw[name] = a[ok]
        return TripData(**kw), dropped

    def with_charging_stop(
        self,
        index: int,
        duration_s: float,
        current_a: float,
        capacity_ah: float,
        resistance_ohm: float = 0.1,
    ) -> TripData:
        """A what-if for tests and validation: a copy of the drive with a charging stop after
        sample ``index`` (a standstill): ``duration_s`` parked at that sample's rate, ``current_a``
        going into the pack (the pack current is ``-current_a``: + = discharging), the terminal
        voltage that sample's plus ``current_a x resistance_ohm``, the BMS's SoC rising by the
        coulomb count (``capacity_ah``); logged aux, HVAC and temperatures held.  The samples
        after the stop are the drive's own, later by the stop and with the SoC higher by its
        charge."""
        k = int(index)
        if not (0 <= k < len(self) - 1 and self.speed_mps[k] == 0.0):
            raise ValueError('with_charging_stop: index must be a standstill, not the last sample')
        if not (duration_s > 0 and capacity_ah > 0 and math.isfinite(current_a)):
            raise ValueError('with_charging_stop: duration_s, capacity_ah > 0, finite current_a')
        dt = float(self.time_s[k + 1] - self.time_s[k])
        n = max(1, int(round(duration_s / dt)))
        j = np.arange(1, n + 1)
        dsoc = current_a * dt * j / 3600.0 / capacity_ah
        stop = {
            'time_s': self.time_s[k] + dt * j,
            'speed_mps': np.zeros(n),
            'grade_rad': np.zeros(n),
            'pack_voltage_v': np.full(n, self.pack_voltage_v[k] + current_a * resistance_ohm),
            'pack_current_a': np.full(n, -float(current_a)),
            'bms_soc': self.bms_soc[k] + dsoc,
        }
        shift = {'time_s': n * dt, 'bms_soc': float(dsoc[-1])}
        kw = {}
        for f in fields(self):
            a = getattr(self, f.name)
            if not isinstance(a, np.ndarray):
                kw[f.name] = a
                continue
            mid = stop.get(f.name, np.full(n, a[k]))
            kw[f.name] = np.concatenate([a[: k + 1], mid, a[k + 1 :] + shift.get(f.name, 0.0)])
        return TripData(**kw)

    @property
    def battery_power_w(self) -> np.ndarray:
        """Measured terminal power V*I [W], + = discharging (NaN where not measured)."""
        return self.pack_voltage_v * self.pack_current_a

    @property
    def distance_m(self) -> np.ndarray:
        """Cumulative distance (trapezoid of the speed), from 0."""
        d = np.zeros(len(self))
        d[1:] = np.cumsum(0.5 * (self.speed_mps[1:] + self.speed_mps[:-1]) * np.diff(self.time_s))
        return d

    @classmethod
    def from_tum(cls, trip, base_load_w: Optional[float] = None) -> TripData:
        """From a :class:`core.tum.TumTrip` (what ``bev import-tum`` writes, as arrays)."""
        from .tum import LV_BASE_LOAD_W, total_aux_power_w

        base = LV_BASE_LOAD_W if base_load_w is None else float(base_load_w)
        return cls(
            name=trip.name,
            time_s=np.asarray(trip.time_s, dtype=float) - float(trip.time_s[0]),
            speed_mps=trip.speed_mps,
            grade_rad=np.nan_to_num(trip.grade_rad),
            aux_power_w=total_aux_power_w(trip, base),
            hvac_power_w=trip.aux_power_w,
            pack_voltage_v=trip.pack_voltage_v,
            pack_current_a=trip.pack_current_a,
            battery_temperature_c=trip.battery_temperature_c,
            ambient_temperature_c=trip.ambient_temperature_c,
            bms_soc=trip.bms_soc,
        )


@dataclass(frozen=True)
class HvacBelief:
    """The HVAC draw ahead as believed at a checkpoint (see the module doc).  Fitted on the fit
    trips by ``validate/validate_forecast.py --part hvac`` (least squares of the remaining HVAC
    energy at the 20/40/60 % checkpoints, relative to the remaining battery energy)."""

    heat_w_per_k: float = 43.0  # steady heating demand per K below the setpoint [W/K]
    cool_w_per_k: float = 118.0  # steady cooling demand per K above the setpoint [W/K]
    setpoint_c: float = 20.9  # ambient temperature of zero steady demand [degC]
    relax_time_s: float = 365.0  # cabin warm-up / pull-down time constant [s]
    now_time_s: float = 60.0  # EMA of the measured HVAC power = "now" [s]
    ambient_window_s: float = 60.0  # mean of the ambient temperature = "now" [s]
    default_ambient_c: float = 15.0  # when no ambient temperature was logged [degC]

    def steady_w(self, ambient_c: float) -> float:
        d = self.setpoint_c - ambient_c
        return self.heat_w_per_k * max(d, 0.0) + self.cool_w_per_k * max(-d, 0.0)

    def ahead_w(self, now_w: float, ambient_c: float, dt_ahead_s: np.ndarray) -> np.ndarray:
        """HVAC power [W] at ``dt_ahead_s`` after the checkpoint."""
        pss = self.steady_w(ambient_c)
        return pss + (now_w - pss) * np.exp(-np.asarray(dt_ahead_s) / self.relax_time_s)

    def now_series(self, time_s: np.ndarray, hvac_w: np.ndarray) -> np.ndarray:
        """The HVAC power "now" at every sample: EMA over ``now_time_s`` (causal; NaN = 0)."""
        return ema(time_s, np.nan_to_num(np.asarray(hvac_w, dtype=float)), self.now_time_s)

    def ambient_now(self, time_s: np.ndarray, ambient_c: np.ndarray, k: int) -> float:
        """Mean of the finite ambient temperatures of the last ``ambient_window_s`` up to k (the
        last finite one before, or ``default_ambient_c``)."""
        t = time_s[: k + 1]
        amb = np.asarray(ambient_c[: k + 1], dtype=float)
        sel = amb[t >= t[-1] - self.ambient_window_s]
        sel = sel[np.isfinite(sel)]
        if not sel.size:
            fin = amb[np.isfinite(amb)]
            sel = fin[-1:] if fin.size else np.array([self.default_ambient_c])
        return float(np.mean(sel))


def ema(time_s: np.ndarray, x: np.ndarray, tau_s: float) -> np.ndarray:
    """Causal exponential moving average of a sampled signal, time constant ``tau_s``:
    ``a_k = a_{k-1} + (1 - exp(-dt_k / tau)) (x_k - a_{k-1})``, ``a_0 = x_0``."""
    tl = np.asarray(time_s, dtype=float).tolist()
    xl = np.asarray(x, dtype=float).tolist()
    out = [0.0] * len(xl)
    if not xl:
        return np.zeros(0)
    a = xl[0]
    out[0] = a
    tp = tl[0]
    for i in range(1, len(xl)):
        ti = tl[i]
        a += (1.0 - math.exp(-(ti - tp) / tau_s)) * (xl[i] - a)
        tp = ti
        out[i] = a
    return np.asarray(out)
