#!/usr/bin/env python3
"""Validate the energy/SOC model against the TUM BMW i3 real-driving trips.

Each trip drives the model (preset ``bmw_i3_2014``) with the logged speed, the
conditioned grade (core/tum.py) and the measured auxiliary load (HVAC columns, see
core/tum.py, plus a constant low-voltage base load). Compared per trip:

* battery energy: model ``summarize(result)['battery_energy_wh']`` vs measured
  integral of V*I dt (discharge positive);
* end-of-trip SOC: the model starts at the trip's first BMS SoC; its SOC at the
  sample of the last logged BMS SoC is compared with that BMS SoC.

Two parameter sets are evaluated, each one set for all trips:

* ``preset``: ``bmw_i3_2014`` exactly as written (LV base load = its ``aux_power_w``,
  430 W, which matches the standstill intercept of the data; air density 1.20).
* ``fitted``: the preset with (a) the air density of each trip computed from its
  measured mean ambient temperature and mean GPS altitude (ISA pressure at that
  altitude; Munich is at ~500 m, so 1.09-1.20 kg/m^3) - a measured input, not a
  fitted value - and (b) ONE global parameter fitted: the rolling-resistance
  coefficient, least squares on the relative energy error of the declared FIT
  subset (odd-numbered A trips: A01, A03, ..., A15, except TripA13 - see EXCLUDED:
  an unmeasured heater load). All other trips are HELD-OUT and reported separately;
  EXCLUDED trips are shown but neither fitted nor counted. Both sets run at the TUM
  test-car mass and BMS-SoC capacity (TEST_CAR).

The BMS SoC refers to the gross cell capacity: coulomb counting gives ~61.5 Ah per
100 % SoC. The model's SOC uses ``capacity_ah`` of the preset; the printed SOC is
the model's own (no rescaling), so a capacity mismatch shows up as SOC error.

TripB02 is flagged: in its first ~200 s the logged pack current and heater power
reach ~130 A / 40 kW while the BMS SoC moves as for a third of that (80 Ah per
100 % SoC over the trip instead of ~61.5). Energy vs V*I is still compared (the
model gets the same logged heater power), but its SOC is excluded from the SOC
statistics: no model can match both the logged current and that SoC.

The motor + inverter loss map of the preset is identified on the FIT subset by
:func:`identify_motor_loss` (printed by main(); see the preset's motor_loss_map comment).

Run:  PYTHONPATH=bev_energy_model python validate/validate_tum.py [--data DIR] [--no-fit]
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, replace
from pathlib import Path
import sys
from typing import Dict, List, Optional, Sequence

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / 'bev_energy_model'))

from bev_energy_model.core import load_vehicle, summarize  # noqa: E402
from bev_energy_model.core import simulate as _simulate  # noqa: E402
from bev_energy_model.core.inputs import DEFAULT_LIMITS  # noqa: E402

# The trips as logged: TripB02's speed signal drops twice within 0.1 s (4.5 -> 1.4 and 9.8 ->
# 0 m/s: -30 and -98 m/s^2), which the model's input rules refuse (core/inputs.py; `bev replay`'s
# model node rejects the ~7 samples after each drop as accel_too_large).  The validation
# integrates every logged sample, as it always did: no acceleration limit here, every other
# rule as everywhere.
TRIP_LIMITS = replace(DEFAULT_LIMITS, max_accel_mps2=float('inf'))


def simulate(*args, **kwargs):
    return _simulate(*args, limits=TRIP_LIMITS, **kwargs)


from bev_energy_model.core.tum import (  # noqa: E402
    TumTrip,
    coulomb_ah,
    distance_km,
    list_tum_trips,
    load_tum_trip,
    measured_energy_wh,
)

DEFAULT_DATA = (REPO / '..' / 'shared' / 'data' / 'tum_i3').resolve()
PRESET = 'bmw_i3_2014'
# Trips whose battery energy contains a load the logged HVAC columns do not measure: they
# are neither fitted on nor counted in the held-out statistics (shown as 'excl').
EXCLUDED = {
    'TripA13': "unmeasured HV heater: 'Requested Heating Power' ramps to 7000 W from "
    't~580 s; standstill V*I is 7.4 kW vs AirCon 0.2 kW (0.9 kW before); '
    'A03-A16 log no heater V/I'
}
FIT_TRIPS = tuple(
    f'TripA{n:02d}' for n in range(1, 17, 2) if f'TripA{n:02d}' not in EXCLUDED
)  # odd-numbered A trips except EXCLUDED
SOC_EXCLUDED = {'TripB02': 'logged current inconsistent with BMS SoC (80 Ah/100 %)'}
# The TUM test car as driven (a test condition, like the air density): 1195 kg DIN kerb
# weight + 2 x 75 kg occupants + ~25 kg logging equipment (ASSUMED; the preset keeps the
# 1270 kg EU kerb weight), and the BMS SoC's capacity: coulomb count per 100 % BMS SoC,
# median over the FIT subset (61.87 A h; printed by main()).
TEST_CAR = dict(mass_kg=1370.0, capacity_ah=61.9)
TARGETS = dict(energy_median_pct=5.0, energy_worst_pct=10.0, soc_median_pts=1.5)


@dataclass
class TripResult:
    name: str
    km: float
    duration_s: float
    measured_wh: float
    model_wh: float
    soc_bms_start: float
    soc_bms_end: float
    soc_model_end: float
    aux_wh: float
    fit: bool

    @property
    def energy_err_pct(self) -> float:
        return 100.0 * (self.model_wh - self.measured_wh) / self.measured_wh

    @property
    def soc_err_pts(self) -> float:
        return 100.0 * (self.soc_model_end - self.soc_bms_end)


def load_trips(root: Path) -> List[TumTrip]:
    return [load_tum_trip(p) for p in list_tum_trips(root)]


def air_density_kgpm3(trip: TumTrip) -> float:
    """Air density from the trip's mean ambient temperature and mean GPS altitude
    (ISA barometric formula for the pressure, dry air)."""
    t_k = float(np.nanmean(trip.ambient_temperature_c)) + 273.15
    h = float(np.nanmean(trip.elevation_m))
    p = 101325.0 * (1.0 - 2.25577e-5 * h) ** 5.25588
    return p / (287.05 * t_k)


#: ISO 28580 temperature correction of tyre rolling resistance, passenger-car (C1) tyres:
#: F_r(25 degC) = F_r(t) * (1 + K_t*(t - 25)), K_t = 0.008 /K (public standard, not fitted).
RR_TEMP_COEFF_PER_K = 0.008
RR_REF_TEMP_C = 25.0


def rr_temperature_factor(trip: TumTrip) -> float:
    """c_rr(t_amb)/c_rr(25 degC) from the trip's mean ambient temperature (ISO 28580)."""
    t = float(np.nanmean(trip.ambient_temperature_c))
    return 1.0 / (1.0 + RR_TEMP_COEFF_PER_K * (t - RR_REF_TEMP_C))


class Variant:
    """A parameter set: the preset plus optional per-trip air density and overrides."""

    def __init__(
        self, vehicle, label: str, base_load_w: float, per_trip_density: bool = False, **overrides
    ):
        self.vehicle = replace(vehicle, **overrides) if overrides else vehicle
        self.label = label
        self.base_load_w = float(base_load_w)
        self.per_trip_density = per_trip_density
        self.overrides = overrides

    def for_trip(self, trip: TumTrip):
        if self.per_trip_density:
            # per-trip test conditions from measured inputs: air density, and the tyre
            # rolling resistance at the trip's ambient temperature (ISO 28580)
            return replace(
                self.vehicle,
                air_density_kgpm3=air_density_kgpm3(trip),
                rolling_resistance=self.vehicle.rolling_resistance * rr_temperature_factor(trip),
            )
        return self.vehicle

    def with_(self, **kw) -> Variant:
        o = dict(self.overrides)
        o.update(kw)
        base = replace(self.vehicle, **kw)
        v = Variant(base, self.label, self.base_load_w, self.per_trip_density)
        v.overrides = o
        return v


# ---- motor + inverter loss identification (presets/bmw_i3_2014.yaml motor_loss_map) --------
#: terms of the loss formula P_loss(w, |T|) [W] (T in N m, w = motor speed in rad/s)
MOTOR_LOSS_TERMS = ('1', 'T^2', 'w', '|T|*w', 'max(w - 600, 0)^2')
MOTOR_LOSS_FW_SPEED_RADPS = 600.0  # field weakening starts at ~base speed (5700 rpm)
MOTOR_LOSS_SPEED_BIN_RADPS = 50.0
MOTOR_LOSS_TORQUE_BIN_NM = 10.0  # signed: traction and regen samples never share a bin
MOTOR_LOSS_MIN_BIN_S = 10.0  # a bin needs >= 10 s of samples
MOTOR_LOSS_STEADY_NMPS = 100.0  # |dT/dt| averaged over 1 s below this: steady torque


def motor_loss_basis(speed_radps, torque_nm) -> np.ndarray:
    """Design matrix of the loss formula, one column per MOTOR_LOSS_TERMS entry."""
    w = np.asarray(speed_radps, dtype=float)
    t = np.abs(np.asarray(torque_nm, dtype=float))
    w, t = np.broadcast_arrays(w, t)
    return np.stack(
        [np.ones_like(w), t * t, w, t * w, np.maximum(w - MOTOR_LOSS_FW_SPEED_RADPS, 0.0) ** 2],
        axis=-1,
    )


def motor_loss_w(coeffs: Sequence[float], speed_radps, torque_nm) -> np.ndarray:
    """P_loss [W] of the formula with ``coeffs`` (MOTOR_LOSS_TERMS order)."""
    return motor_loss_basis(speed_radps, torque_nm) @ np.asarray(coeffs, dtype=float)


def identify_motor_loss(
    trips: Sequence[TumTrip],
    preset: str = PRESET,
    base_load_w: Optional[float] = None,
    names: Optional[Sequence[str]] = None,
) -> Dict[str, object]:
    """Identify the motor + inverter loss formula of ``presets/<preset>.yaml`` on ``names``
    (default: the declared FIT subset; other trips in ``trips`` are ignored).

    Per 10 Hz sample with the car moving (v > 0): loss = measured V*I - measured HVAC
    (TumTrip.aux_power_w) - LV base load (default: the preset's aux_power_w, 430 W) -
    logged motor torque x motor speed (w = v / wheel_radius * gear_ratio of the preset).
    Kept are samples with a logged torque, a steady torque (|dT/dt| averaged over 1 s
    < MOTOR_LOSS_STEADY_NMPS: the logged torque and V*I are not sampled at exactly the same
    instant, so transients give large spurious residuals of either sign) and not at the
    regen torque floor (T > -(regen_max_torque_nm - 2); there the car blends in the friction
    brakes and the regen is limited).  Samples are binned (50 rad/s x 10 N m, signed
    torque); bins with >= 10 s of samples give one point each: the medians of w, T and loss
    (robust to the heavy-tailed residuals).  The 5 coefficients of
        P_loss = c0 + c1*T^2 + c2*w + c3*|T|*w + c4*max(w - 600, 0)^2
    are the non-negative least-squares fit on those points (every bin weighs the same, so
    the fit covers the operating map instead of the most frequent city speeds).
    Returns dict(coeffs, terms, n_bins, n_samples, rms_bins_w, trips)."""
    from scipy.optimize import nnls

    veh = load_vehicle(preset)
    base = veh.aux_power_w if base_load_w is None else float(base_load_w)
    use = set(FIT_TRIPS if names is None else names)
    k_w = veh.gear_ratio / veh.wheel_radius_m
    t_floor = -(veh.regen_max_torque_nm - 2.0)
    ws, ts, ls, used = [], [], [], []
    for tr in trips:
        if tr.name not in use:
            continue
        torque = np.asarray(tr.motor_torque_nm, dtype=float)
        ok_t = np.isfinite(torque)
        if not ok_t.any():
            continue
        w = tr.speed_mps * k_w
        loss = tr.battery_power_w - tr.aux_power_w - base - np.where(ok_t, torque, 0.0) * w
        dtdt = np.abs(np.gradient(np.where(ok_t, torque, 0.0), tr.time_s))
        dtdt = np.convolve(dtdt, np.ones(11) / 11.0, mode='same')  # 1 s centred mean
        m = (
            (tr.speed_mps > 0.0)
            & ok_t
            & np.isfinite(loss)
            & (dtdt < MOTOR_LOSS_STEADY_NMPS)
            & (torque > t_floor)
        )
        ws.append(w[m])
        ts.append(torque[m])
        ls.append(loss[m])
        used.append(tr.name)
    w = np.concatenate(ws) if ws else np.zeros(0)
    torque = np.concatenate(ts) if ts else np.zeros(0)
    loss = np.concatenate(ls) if ls else np.zeros(0)
    iw = np.floor(w / MOTOR_LOSS_SPEED_BIN_RADPS).astype(np.int64)
    it = np.floor(torque / MOTOR_LOSS_TORQUE_BIN_NM).astype(np.int64)
    key = iw * 100000 + it
    uk, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
    min_n = int(round(MOTOR_LOSS_MIN_BIN_S * 10.0))  # 10 Hz data
    order = np.argsort(inv, kind='stable')
    starts = np.concatenate([[0], np.cumsum(cnt)])
    pts = []
    for b in np.flatnonzero(cnt >= min_n):
        sel = order[starts[b] : starts[b + 1]]
        pts.append((np.median(w[sel]), np.median(torque[sel]), np.median(loss[sel])))
    if len(pts) < len(MOTOR_LOSS_TERMS):
        raise ValueError(f'identify_motor_loss: only {len(pts)} bins with >= {min_n} samples')
    p = np.array(pts)
    X = motor_loss_basis(p[:, 0], p[:, 1])
    coeffs, _ = nnls(X, p[:, 2])
    rms = float(np.sqrt(np.mean((X @ coeffs - p[:, 2]) ** 2)))
    return dict(
        coeffs=coeffs,
        terms=MOTOR_LOSS_TERMS,
        n_bins=len(pts),
        n_samples=int(w.size),
        rms_bins_w=rms,
        trips=used,
    )


def format_motor_loss(coeffs: Sequence[float]) -> str:
    c = [float(x) for x in coeffs]
    return (
        f'P_loss = {c[0]:.4g} + {c[1]:.4g}*T^2 + {c[2]:.4g}*w + {c[3]:.4g}*|T|*w + '
        f'{c[4]:.4g}*max(w - {MOTOR_LOSS_FW_SPEED_RADPS:.0f}, 0)^2 [W]'
    )


def trip_battery_temperature_c(trip: TumTrip) -> np.ndarray:
    """Logged battery temperature (forward-filled; 25 degC if never logged) - drives the
    preset's optional regen-power-vs-temperature limit (none in bmw_i3_2014: the trips
    reach ~53 kW regen at 9-32 degC battery temperature)."""
    tb = np.asarray(trip.battery_temperature_c, dtype=float)
    if not np.isfinite(tb).any():
        return np.full(tb.shape, 25.0)
    idx = np.where(np.isfinite(tb), np.arange(tb.size), 0)
    np.maximum.accumulate(idx, out=idx)
    out = tb[idx]
    first = np.flatnonzero(np.isfinite(tb))[0]
    out[:first] = tb[first]
    return out


def run_trip(variant: Variant, trip: TumTrip, fit: bool) -> TripResult:
    vehicle = variant.for_trip(trip)
    aux = trip.aux_power_w + variant.base_load_w
    soc0 = trip.soc_start()
    res = simulate(
        vehicle,
        trip.time_s,
        trip.speed_mps,
        grade_rad=trip.grade_rad,
        aux_power_w=aux,
        soc0=soc0,
        battery_temperature_c=trip_battery_temperature_c(trip),
    )
    summ = summarize(res)
    valid = np.flatnonzero(np.isfinite(trip.bms_soc))
    k_end = int(valid[-1])
    soc_model = np.asarray(res.soc, dtype=float)
    aux_wh = float(np.sum(0.5 * (aux[1:] + aux[:-1]) * np.diff(trip.time_s)) / 3600.0)
    return TripResult(
        name=trip.name,
        km=distance_km(trip),
        duration_s=trip.duration_s,
        measured_wh=measured_energy_wh(trip),
        model_wh=float(summ['battery_energy_wh']),
        soc_bms_start=soc0,
        soc_bms_end=float(trip.bms_soc[k_end]),
        soc_model_end=float(soc_model[k_end]),
        aux_wh=aux_wh,
        fit=fit,
    )


def fit_rolling_resistance(
    variant: Variant, trips: Sequence[TumTrip], lo: float = 0.004, hi: float = 0.020
) -> float:
    """Global rolling-resistance coefficient minimising the sum of squared relative
    energy errors on ``trips`` (the FIT subset). The trip energy is very nearly
    affine in c_rr, so a linear least-squares step from two evaluations plus one
    secant refinement is exact to well below 0.1 %."""
    meas = np.array([measured_energy_wh(t) for t in trips])
    w = 1.0 / meas**2

    def energies(c):
        v = variant.with_(rolling_resistance=float(c))
        return np.array([run_trip(v, t, True).model_wh for t in trips])

    def step(c0, e0, c1, e1):
        slope = (e1 - e0) / (c1 - c0)
        return c0 + float(np.sum(w * slope * (meas - e0)) / np.sum(w * slope**2))

    c0, c1 = 0.006, 0.014
    e0, e1 = energies(c0), energies(c1)
    c2 = float(np.clip(step(c0, e0, c1, e1), lo, hi))
    e2 = energies(c2)
    c3 = float(
        np.clip(
            step(c2, e2, c1 if abs(c1 - c2) > 1e-4 else c0, e1 if abs(c1 - c2) > 1e-4 else e0),
            lo,
            hi,
        )
    )
    return c3


def evaluate(variant: Variant, trips: Sequence[TumTrip]) -> List[TripResult]:
    return [run_trip(variant, t, t.name in FIT_TRIPS) for t in trips]


def build_variants(trips: Sequence[TumTrip], preset: str = PRESET):
    """(preset-as-written, fitted) variants; the fit uses only FIT_TRIPS."""
    vehicle = replace(load_vehicle(preset), **TEST_CAR)
    as_written = Variant(
        vehicle,
        f'preset (rho as written) at TUM test mass {TEST_CAR["mass_kg"]:.0f} kg',
        vehicle.aux_power_w,
    )
    dens = Variant(vehicle, 'fitted', vehicle.aux_power_w, per_trip_density=True)
    crr = fit_rolling_resistance(dens, [t for t in trips if t.name in FIT_TRIPS])
    crr = round(crr, 4)
    fitted = dens.with_(rolling_resistance=crr)
    fitted.label = (
        f'fitted: per-trip air density + ISO 28580 c_rr(T_amb) + c_rr(25 C) {crr:.4f} '
        f'(fit on odd A trips except {", ".join(EXCLUDED)}; preset {vehicle.rolling_resistance})'
    )
    return as_written, fitted


def stats(rows: Sequence[TripResult]) -> Dict[str, float]:
    if not rows:
        return {}
    e = np.array([abs(r.energy_err_pct) for r in rows])
    es = np.array([r.energy_err_pct for r in rows])
    s_rows = [r for r in rows if r.name not in SOC_EXCLUDED]
    s = np.array([abs(r.soc_err_pts) for r in s_rows]) if s_rows else np.array([np.nan])
    return dict(
        n=len(rows),
        energy_median_pct=float(np.median(e)),
        energy_worst_pct=float(e.max()),
        energy_bias_pct=float(np.median(es)),
        soc_n=len(s_rows),
        soc_median_pts=float(np.median(s)),
        soc_worst_pts=float(np.max(s)),
    )


def meets_targets(st: Dict[str, float]) -> bool:
    return (
        st['energy_median_pct'] <= TARGETS['energy_median_pct']
        and st['energy_worst_pct'] <= TARGETS['energy_worst_pct']
        and st['soc_median_pts'] <= TARGETS['soc_median_pts']
    )


def print_table(rows: Sequence[TripResult], title: str) -> None:
    print(title)
    hdr = (
        f'{"trip":<8} {"set":<4} {"km":>6} {"meas Wh":>8} {"model Wh":>9} {"err %":>7} '
        f'{"Wh/km":>6} {"aux Wh":>7} {"SOC0":>6} {"SOCend BMS":>10} {"model":>6} {"dSOC pt":>7}'
    )
    print(hdr)
    print('-' * len(hdr))
    for r in rows:
        flag = ' *' if r.name in SOC_EXCLUDED else ''
        tag = 'excl' if r.name in EXCLUDED else ('fit' if r.fit else 'held')
        print(
            f'{r.name:<8} {tag:<4} {r.km:6.2f} {r.measured_wh:8.0f} '
            f'{r.model_wh:9.0f} {r.energy_err_pct:+7.1f} {r.measured_wh / r.km:6.1f} '
            f'{r.aux_wh:7.0f} {100 * r.soc_bms_start:6.1f} {100 * r.soc_bms_end:10.1f} '
            f'{100 * r.soc_model_end:6.1f} {r.soc_err_pts:+7.2f}{flag}'
        )
    for name, why in SOC_EXCLUDED.items():
        if any(r.name == name for r in rows):
            print(f'  * {name}: SOC excluded from SOC stats ({why})')
    for name, why in EXCLUDED.items():
        if any(r.name == name for r in rows):
            print(f'  excl {name}: not fitted, not in held-out stats ({why})')


def held_out(rows: Sequence[TripResult]) -> List[TripResult]:
    """Rows that are neither in the FIT subset nor EXCLUDED."""
    return [r for r in rows if not r.fit and r.name not in EXCLUDED]


def print_stats(rows: Sequence[TripResult]) -> Dict[str, Dict[str, float]]:
    groups = {
        'fit (odd A)': [r for r in rows if r.fit],
        'held-out': held_out(rows),
        'held-out A': [r for r in held_out(rows) if r.name.startswith('TripA')],
        'held-out B': [r for r in held_out(rows) if r.name.startswith('TripB')],
        'all': [r for r in rows if r.name not in EXCLUDED],
    }
    out = {}
    print(
        f'{"group":<12} {"n":>3} {"|E err| median %":>17} {"worst %":>8} {"bias %":>7} '
        f'{"|SOC err| median pt":>20} {"worst pt":>9}'
    )
    for g, rs in groups.items():
        if not rs:
            continue
        st = stats(rs)
        out[g] = st
        print(
            f'{g:<12} {st["n"]:3d} {st["energy_median_pct"]:17.2f} {st["energy_worst_pct"]:8.2f} '
            f'{st["energy_bias_pct"]:+7.2f} {st["soc_median_pts"]:20.2f} '
            f'{st["soc_worst_pts"]:9.2f}'
        )
    return out


def standstill_base_w(trips: Sequence[TumTrip]) -> float:
    """Median over trips of mean(V*I - HVAC) at standstill (v = 0, |torque| < 1 N m)."""
    vals = []
    for t in trips:
        st = (t.speed_mps == 0) & (np.abs(np.nan_to_num(t.motor_torque_nm)) < 1.0)
        if st.sum() > 50 and t.name not in SOC_EXCLUDED:
            vals.append(float(np.mean(t.battery_power_w[st] - t.aux_power_w[st])))
    return float(np.median(vals))


def cruise_force_residuals(
    variant: Variant,
    trips: Sequence[TumTrip],
    bands=((20, 40), (40, 60), (60, 80), (80, 100), (100, 130)),
):
    """Mean (measured - model) battery power / speed [N] at steady cruise
    (|a| < 0.05 m/s^2 over 2-3 s, |grade| < 1 %) per speed band [km/h], for the
    A (summer) and B (winter) trips: a road-load + drivetrain-loss residual."""

    def sm(x, n):
        return np.convolve(x, np.ones(n) / n, mode='same')

    acc = {g: {b: [0.0, 0.0, 0] for b in bands} for g in ('A', 'B')}
    for t in trips:
        if t.name in SOC_EXCLUDED or t.name in EXCLUDED:
            continue
        vehicle = variant.for_trip(t)
        aux = t.aux_power_w + variant.base_load_w
        r = simulate(
            vehicle,
            t.time_s,
            t.speed_mps,
            grade_rad=t.grade_rad,
            aux_power_w=aux,
            soc0=t.soc_start(),
        )
        v = sm(t.speed_mps, 20)
        a = sm(np.gradient(t.speed_mps, t.time_s), 30)
        dp = sm(t.battery_power_w - np.asarray(r.battery_power_w), 20)
        g = 'B' if t.name.startswith('TripB') else 'A'
        for lo, hi in bands:
            m = (np.abs(a) < 0.05) & (np.abs(t.grade_rad) < 0.01) & (v * 3.6 > lo) & (v * 3.6 < hi)
            if m.sum():
                acc[g][(lo, hi)][0] += float(dp[m].sum())
                acc[g][(lo, hi)][1] += float(v[m].sum())
                acc[g][(lo, hi)][2] += int(m.sum())
    out = {}
    for g in acc:
        out[g] = {
            b: (acc[g][b][0] / acc[g][b][1] if acc[g][b][2] > 300 else float('nan')) for b in bands
        }
    return out


def report(variant: Variant, trips: Sequence[TumTrip]) -> Dict[str, Dict[str, float]]:
    rows = evaluate(variant, trips)
    print_table(rows, f'== {variant.label}: base load {variant.base_load_w:.0f} W + measured HVAC')
    print()
    st = print_stats(rows)
    ok = meets_targets(st['held-out'])
    print(
        f'targets on held-out (median |E err| <= {TARGETS["energy_median_pct"]} %, worst <= '
        f'{TARGETS["energy_worst_pct"]} %, median |SOC err| <= {TARGETS["soc_median_pts"]} pt): '
        f'{"MET" if ok else "NOT MET"}'
    )
    print()
    return st


def energy_split(variant: Variant, trips: Sequence[TumTrip]) -> List[Dict[str, float]]:
    """Where each trip's energy error comes from, using the logged motor torque as a second
    measurement [Wh]:

    * mech: integral of the motor shaft power, measured (logged torque x motor speed from the
      logged speed) vs model (motor_mech_power_w), split into traction (> 0) and regen (< 0);
      this side holds the road load, the grade, the mass and the driving;
    * overhead: battery (terminal) energy - HVAC - LV base load - net shaft energy, measured vs
      model, i.e. the motor + inverter losses plus any load the log does not show (gearbox losses
      are on the shaft side of it, battery losses before the terminals);
    * heater request: share of the time 'Requested Heating Power' > 500 W in trips whose log
      has no heater draw column (A03-A16), and the standstill excess V*I - HVAC - base load
      [W] (what an unlogged load draws when the car stands; ~0 when nothing is missing).
    """
    out = []
    for tr in trips:
        veh = variant.for_trip(tr)
        aux = tr.aux_power_w + variant.base_load_w
        r = simulate(
            veh,
            tr.time_s,
            tr.speed_mps,
            grade_rad=tr.grade_rad,
            aux_power_w=aux,
            soc0=tr.soc_start(),
            battery_temperature_c=trip_battery_temperature_c(tr),
        )
        dt = np.diff(tr.time_s)

        def wh(x, dt=dt):  # trapezoid, as measured_energy_wh (NaN samples count as 0)
            x = np.nan_to_num(np.asarray(x, dtype=float))
            return float(np.sum(0.5 * (x[1:] + x[:-1]) * dt) / 3600.0)

        w = tr.speed_mps * veh.gear_ratio / veh.wheel_radius_m
        pm = np.nan_to_num(tr.motor_torque_nm) * w
        mm = np.asarray(r.motor_mech_power_w)
        meas, model = measured_energy_wh(tr), wh(r.battery_power_w)
        row = dict(
            name=tr.name,
            measured_wh=meas,
            model_wh=model,
            mech_traction_meas_wh=wh(np.clip(pm, 0, None)),
            mech_traction_model_wh=wh(np.clip(mm, 0, None)),
            mech_regen_meas_wh=wh(np.clip(pm, None, 0)),
            mech_regen_model_wh=wh(np.clip(mm, None, 0)),
        )
        row['overhead_meas_wh'] = meas - wh(aux) - wh(pm)
        row['overhead_model_wh'] = model - wh(aux) - wh(mm)
        req = tr.requested_heating_w
        logged_heater = tr.layout not in ('A23',)  # 23-column A layout: no heater draw column
        row['heater_request_share'] = (
            float(np.mean(np.nan_to_num(req) > 500.0))
            if req is not None and not logged_heater
            else 0.0
        )
        v = tr.speed_mps
        still = np.convolve((v < 0.01).astype(float), np.ones(31) / 31.0, mode='same') > 0.999
        exc = (tr.battery_power_w - aux)[still]
        row['standstill_excess_w'] = float(np.nanmean(exc)) if exc.size > 50 else float('nan')
        out.append(row)
    return out


def print_energy_split(variant: Variant, trips: Sequence[TumTrip]) -> None:
    print(
        f'energy split ({variant.label.split(":")[0]} parameter set): '
        'shaft energy from the logged motor torque vs model, and the rest [Wh]'
    )
    hdr = (
        f'{"trip":<8} {"err %":>6} {"trac meas":>9} {"model":>6} {"d %":>6} {"regen meas":>10} '
        f'{"model":>6} {"overhead meas":>13} {"model":>6} {"heat req":>8} {"still excess W":>14}'
    )
    print(hdr)
    print('-' * len(hdr))
    for r in energy_split(variant, trips):
        d = (
            100.0
            * (r['mech_traction_model_wh'] - r['mech_traction_meas_wh'])
            / max(r['mech_traction_meas_wh'], 1.0)
        )
        print(
            f'{r["name"]:<8} {100 * (r["model_wh"] - r["measured_wh"]) / r["measured_wh"]:+6.1f} '
            f'{r["mech_traction_meas_wh"]:9.0f} {r["mech_traction_model_wh"]:6.0f} {d:+6.1f} '
            f'{r["mech_regen_meas_wh"]:10.0f} {r["mech_regen_model_wh"]:6.0f} '
            f'{r["overhead_meas_wh"]:13.0f} {r["overhead_model_wh"]:6.0f} '
            f'{100 * r["heater_request_share"]:7.0f}% {r["standstill_excess_w"]:14.0f}'
        )
    print(
        '  (a model traction error of either sign with a matching overhead = the road load '
        'differs from trip to trip; a measured overhead above the model with a heater request = '
        'an unlogged heater draw)'
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description='Validate the model on the TUM BMW i3 trips')
    ap.add_argument('--data', type=Path, default=DEFAULT_DATA, help='tum_i3 directory')
    ap.add_argument('--preset', default=PRESET)
    ap.add_argument('--no-diagnostics', action='store_true', help='skip the cruise-force table')
    args = ap.parse_args(argv)
    if not (args.data / 'Overview.csv').is_file():
        print(
            f'validate_tum: TUM i3 data not found at {args.data} (expected ../shared/data/tum_i3)',
            file=sys.stderr,
        )
        return 2
    trips = load_trips(args.data)
    as_written, fitted = build_variants(trips, args.preset)
    vehicle = as_written.vehicle
    print(
        f'preset {args.preset}: mass {vehicle.mass_kg} kg, c_rr {vehicle.rolling_resistance}, '
        f'rho {vehicle.air_density_kgpm3}, '
        f'Cd*A {vehicle.drag_coefficient * vehicle.frontal_area_m2:.3f} m^2, '
        f'capacity {vehicle.capacity_ah} Ah, aux {vehicle.aux_power_w} W'
    )
    ah = [
        coulomb_ah(t) / (t.soc_start() - t.soc_end())
        for t in trips
        if t.name in FIT_TRIPS and t.soc_start() - t.soc_end() > 0.05
    ]
    print(
        f'data: coulomb count per 100 % BMS SoC (fit trips) median {np.median(ah):.2f} Ah; '
        f'standstill V*I - HVAC median {standstill_base_w(trips):.0f} W'
    )
    print(f'FIT subset: {", ".join(FIT_TRIPS)}; all other trips HELD-OUT')
    ml = identify_motor_loss(trips, args.preset)
    print(
        f'motor loss identified on FIT ({ml["n_bins"]} bins, {ml["n_samples"]} samples, bin RMS '
        f'{ml["rms_bins_w"]:.0f} W): {format_motor_loss(ml["coeffs"])}'
    )
    print()
    report(as_written, trips)
    report(fitted, trips)
    if not args.no_diagnostics:
        print_energy_split(fitted, trips)
        print()
        print(
            'cruise residual, (measured - model) power / speed [N], steady speed, |grade| < 1 %:'
        )
        for v in (as_written, fitted):
            res = cruise_force_residuals(v, trips)
            for g, d in res.items():
                cells = '  '.join(f'{lo}-{hi} km/h {x:+5.0f}' for (lo, hi), x in d.items())
                print(f'  {v.label[:17]:<17} {g}: {cells}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
