"""Loader for the TUM BMW i3 real-driving data set.

Source: Steinstraeter, Buberger, Trifonov, "Battery and Heating Data in Real
Driving Cycles", IEEE DataPort, 2020, doi:10.21227/6jr9-5235.

Files are ``;``-separated, ISO-8859-1, CRLF, one header line with units, 10 Hz.
Three layouts exist (the loader looks columns up by *name*, never by position):

* 28 columns: TripA01, TripA02 (with ``Heating Power LIN [W]`` and heater V/I),
* 23/24 columns: TripA03-A16 (no LIN / heater V/I columns; A11 has a trailing ``;``),
* 48 columns: TripBxx (adds cabin/vent temperatures; one header name is duplicated,
  the first occurrence wins).

Conventions of :class:`TumTrip` (all SI, units in the names):

* ``pack_current_a``: **+ = discharging** (the files use + = charging; the sign is
  flipped here).
* ``bms_soc``/``displayed_soc``: fractions 0..1, NaN where the cell is empty.
* ``aux_power_w``: measured HVAC electrical load only (see :func:`hvac_power_w`);
  the constant low-voltage base load is *not* included, use
  :func:`total_aux_power_w` / :data:`LV_BASE_LOAD_W` for that.
* ``grade_rad``: conditioned road grade (see :func:`condition_grade`).

HVAC columns - what the data shows
----------------------------------
A regression of battery power on the HVAC columns at standstill (v = 0, torque ~ 0)
per trip gives:

* ``AirCon Power [kW]``: slope ~1 (0.8-1.25) on every summer trip -> it is the
  electrical draw of the A/C compressor, in kW, in all layouts.
* ``Heating Power CAN [kW]`` in the A trips: slope ~0; it sits at e.g. a constant
  5.3 kW through all of TripA06 (26 degC ambient), which alone would exceed the
  measured trip energy. It is not an electrical load there -> ignored for A trips.
* ``Requested Heating Power [W]``: a request/set-point (constant 85 on some A trips,
  7000 on rainy TripA16 whose whole trip energy is 3.7 kWh) -> never used.
* B trips: ``Heating Power CAN [kW]`` x1000, ``Heating Power LIN [W]`` and
  ``Heater Voltage [V]`` x ``Heater Current [A]`` agree to ~1 %, and the standstill
  slope of battery power on V*I is ~1 -> the HV heater's electrical power.

Rule (:func:`hvac_power_w`): ``aux = AirCon[kW]*1000 + heater``, where ``heater`` is
``Heating Power LIN [W]`` when that column exists (B trips, A01/A02), else
``Heater Voltage*Heater Current`` when those exist, else 0 (A03-A16). Components are
clipped at >= 0; empty cells are forward-filled (then 0).

The standstill regression intercept (battery power with HVAC = 0) is 300-570 W,
median ~430 W: DC/DC + 12 V consumers + idle electronics. That is the default
:data:`LV_BASE_LOAD_W`; validation code may refit it.

Grade conditioning
------------------
See :func:`condition_grade`: elevation is resampled onto a uniform grid in
*distance travelled* (so standstill does not weight the fit), smoothed with a
centred moving average of ``window_m`` metres (default 300 m, applied twice =
triangular kernel), differentiated with respect to distance, clipped to +-15 %
and set to zero at standstill.

What the raw elevation looks like: integer metres, linearly interpolated in time
between sparse GPS fixes (so it keeps ramping while the car stands still) and with
occasional jumps at standstill (TripB02: +28 m at t = 200 s; TripB03: -6 m before
the car moves). Elevation change at zero distance cannot be road; the method puts
mid-trip standstill jumps onto the surrounding ``window_m`` of road (so the net
change is kept), and drops standstill drift before the first / after the last
movement (ends extended by the line fitted to the first/last ``window_m/2`` of road).
Checks (tests/validation/test_tum_loader.py): the net height change implied by the
grade equals the raw net change between the first and last moving samples
(:func:`raw_net_elevation_change_m`) to within 3 m on every trip, and the total
climb/descent it implies is within a few metres of the raw climb/descent counted
with a 2 m hysteresis (:func:`hysteresis_climb_descent_m`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import datetime as _dt
import io
import os
from pathlib import Path
import re
from typing import Dict, List, Optional, Tuple, Union

import numpy as np

from .tum_csv import _NEEDED, _decode, _read_table

__all__ = [
    'TumTrip',
    'LV_BASE_LOAD_W',
    'load_tum_trip',
    'hvac_valid',
    'current_sign_check',
    'CurrentSignCheck',
    'list_tum_trips',
    'load_overview',
    'overview_date',
    'berlin_epoch',
    'measured_energy_wh',
    'coulomb_ah',
    'distance_km',
    'hvac_power_w',
    'total_aux_power_w',
    'condition_grade',
    'implied_climb_descent_m',
    'hysteresis_climb_descent_m',
    'raw_net_elevation_change_m',
]

PathLike = Union[str, 'os.PathLike[str]']

#: Default constant low-voltage/base electrical load [W] (not included in
#: ``TumTrip.aux_power_w``). Median standstill intercept over the trips.
LV_BASE_LOAD_W = 430.0


@dataclass(frozen=True, eq=False)
class TumTrip:
    """One TUM i3 trip; arrays are per sample (10 Hz), SI units in the names."""

    name: str
    time_s: np.ndarray
    speed_mps: np.ndarray
    elevation_m: np.ndarray  #: raw GPS elevation
    grade_rad: np.ndarray  #: conditioned grade (see condition_grade)
    pack_voltage_v: np.ndarray
    pack_current_a: np.ndarray  #: + = discharging
    bms_soc: np.ndarray  #: 0..1, NaN where empty
    displayed_soc: np.ndarray  #: 0..1, NaN where empty
    aux_power_w: np.ndarray  #: measured HVAC electrical load (no LV base load)
    ambient_temperature_c: np.ndarray
    battery_temperature_c: np.ndarray
    motor_torque_nm: np.ndarray = field(repr=False)
    requested_heating_w: Optional[np.ndarray] = field(default=None, repr=False)  #: 'Requested
    #: Heating Power [W]' (the HV heater's request, not its draw; NaN where empty), None if absent
    layout: str = ''  #: e.g. "A28", "A23", "B48"
    path: str = ''
    #: canonical key -> True where the file's cell held a number (False: empty / not a number;
    #: the arrays above forward-fill speed, voltage, current and HVAC there, the rest is NaN)
    valid: Dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    #: canonical key -> the header cell it was read from, with a note when the unit was
    #: converted or absent (e.g. "'Velocity [km/h]]]' (column 2)")
    columns: Dict[str, str] = field(default_factory=dict, repr=False)
    encoding: str = ''  #: how the file was decoded (iso-8859-1, utf-8, utf-8 with BOM, utf-16)
    current_sign: str = 'charging'  #: what + meant in the file's current column

    def __len__(self) -> int:
        return int(self.time_s.size)

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1] - self.time_s[0])

    @property
    def battery_power_w(self) -> np.ndarray:
        """Measured terminal power V*I, + = discharging."""
        return self.pack_voltage_v * self.pack_current_a

    @property
    def distance_m(self) -> np.ndarray:
        """Cumulative distance from the speed trace (trapezoid), starts at 0."""
        return _cumtrapz(self.speed_mps, self.time_s)

    def soc_start(self) -> float:
        """First non-NaN BMS SoC (fraction)."""
        return _first_valid(self.bms_soc)

    def soc_end(self) -> float:
        """Last non-NaN BMS SoC (fraction)."""
        return _first_valid(self.bms_soc[::-1])


# --------------------------------------------------------------------------- helpers


def _cumtrapz(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    out = np.zeros_like(np.asarray(y, dtype=float))
    if y.size > 1:
        out[1:] = np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(x))
    return out


def _first_valid(a: np.ndarray) -> float:
    idx = np.flatnonzero(np.isfinite(a))
    return float(a[idx[0]]) if idx.size else float('nan')


def _ffill(a: np.ndarray, fill: float = 0.0) -> np.ndarray:
    """Forward-fill NaNs (leading NaNs -> next valid value, or ``fill``)."""
    a = np.asarray(a, dtype=float)
    ok = np.isfinite(a)
    if ok.all():
        return a.copy()
    if not ok.any():
        return np.full_like(a, fill)
    idx = np.where(ok, np.arange(a.size), 0)
    np.maximum.accumulate(idx, out=idx)
    out = a[idx]
    first = np.flatnonzero(ok)[0]
    out[:first] = a[first]
    return out


# --------------------------------------------------------------------------- grade


def condition_grade(
    time_s: np.ndarray,
    speed_mps: np.ndarray,
    elevation_m: np.ndarray,
    window_m: float = 300.0,
    step_m: float = 5.0,
    max_grade: float = 0.15,
    standstill_mps: float = 0.3,
) -> np.ndarray:
    """Physically plausible road grade [rad] from noisy, stepped GPS elevation.

    1. distance s(t) = trapezoidal integral of speed;
    2. elevation resampled on a uniform ``step_m`` grid in s (samples at the same
       s - standstill - are averaged first, so time spent stopped has no weight);
    3. smoothed with a centred moving average of ``window_m`` applied twice
       (triangular kernel, effective half-width ``window_m``); the ends are
       extended by the straight line fitted to the first/last ``window_m/2`` of
       road so that end levels (and so the net height change) are preserved;
    4. slope dh/ds by central differences, clipped to +-``max_grade`` (15 %),
       converted to an angle with arctan;
    5. mapped back to the time samples by s(t), and set to 0 where
       speed < ``standstill_mps``.
    """
    t = np.asarray(time_s, dtype=float)
    v = np.clip(np.nan_to_num(np.asarray(speed_mps, dtype=float)), 0.0, None)
    h = _ffill(np.asarray(elevation_m, dtype=float))
    n = t.size
    if n < 2:
        return np.zeros(n)
    s = _cumtrapz(v, t)
    total = s[-1]
    if total < 4 * step_m:
        return np.zeros(n)
    # average h over samples sharing (almost) the same distance
    key = np.round(s / 0.01).astype(np.int64)  # 1 cm bins
    uk, inv = np.unique(key, return_inverse=True)
    cnt = np.bincount(inv)
    su = np.bincount(inv, weights=s) / cnt
    hu = np.bincount(inv, weights=h) / cnt
    grid = np.arange(0.0, total + step_m, step_m)
    hg = np.interp(grid, su, hu)
    hs = _smooth_preserving_ends(hg, max(int(round(window_m / step_m)), 1))
    slope = np.gradient(hs, step_m)
    slope = np.clip(slope, -max_grade, max_grade)
    grade = np.arctan(np.interp(s, grid, slope))
    grade[v < standstill_mps] = 0.0
    return grade


def _smooth_preserving_ends(y: np.ndarray, w: int) -> np.ndarray:
    """Moving average (width w samples) applied twice; the signal is extended at
    both ends by the straight line fitted to its first/last w/2 samples, so a
    linear trend passes through unchanged and the end levels are kept."""
    if w <= 1 or y.size < 3:
        return y.copy()
    k = min(max(w // 2, 2), y.size)
    ker = np.ones(w) / w
    out = y
    for _ in range(2):
        xl = np.arange(k, dtype=float)
        bl, al = np.polyfit(xl, out[:k], 1)
        br, ar = np.polyfit(xl, out[-k:], 1)
        left = al + bl * np.arange(-w, 0, dtype=float)
        right = ar + br * np.arange(k, k + w, dtype=float)
        padded = np.concatenate([left, out, right])
        out = np.convolve(padded, ker, mode='same')[w:-w]
    return out


def implied_climb_descent_m(trip: TumTrip) -> tuple:
    """(climb, descent, net) in m implied by ``trip.grade_rad``: integral of
    sin(grade) ds split by sign (descent returned positive)."""
    ds = np.diff(trip.distance_m)
    g = 0.5 * (np.sin(trip.grade_rad[1:]) + np.sin(trip.grade_rad[:-1]))
    dh = g * ds
    climb = float(dh[dh > 0].sum())
    descent = float(-dh[dh < 0].sum())
    return climb, descent, climb - descent


def raw_net_elevation_change_m(
    trip: TumTrip, moving_only: bool = True, standstill_mps: float = 0.3
) -> float:
    """Net change of the raw elevation [m]: last minus first sample, or (default)
    between the first and last samples where the car moves - GPS altitude drifts
    while parked at the start/end of a trip and that drift is not road."""
    h = _ffill(trip.elevation_m)
    if moving_only:
        idx = np.flatnonzero(trip.speed_mps >= standstill_mps)
        if idx.size >= 2:
            return float(h[idx[-1]] - h[idx[0]])
    return float(h[-1] - h[0])


def hysteresis_climb_descent_m(elevation_m: np.ndarray, deadband_m: float = 2.0) -> tuple:
    """(climb, descent, net) of a raw elevation trace counting only moves larger
    than ``deadband_m`` from the last turning point (removes 1 m GPS steps/noise)."""
    h = _ffill(np.asarray(elevation_m, dtype=float))
    ref = h[0]
    climb = descent = 0.0
    for x in h[1:]:
        d = x - ref
        if d >= deadband_m:
            climb += d
            ref = x
        elif d <= -deadband_m:
            descent -= d
            ref = x
    return climb, descent, float(h[-1] - h[0])


# --------------------------------------------------------------------------- HVAC


def hvac_power_w(columns: Dict[str, np.ndarray], n: int) -> np.ndarray:
    """Measured HVAC electrical power [W] from the raw columns (see module doc).

    ``columns`` maps canonical keys ('aircon', 'heat_lin', 'heater_v', 'heater_i')
    to raw arrays in file units; absent keys mean the column is absent.
    """
    ac = columns.get('aircon')
    ac_w = np.zeros(n) if ac is None else np.clip(_ffill(ac) * 1000.0, 0.0, None)
    if 'heat_lin' in columns:
        heat = _ffill(columns['heat_lin'])
    elif 'heater_v' in columns and 'heater_i' in columns:
        heat = _ffill(columns['heater_v']) * _ffill(columns['heater_i'])
    else:
        # 23/24-column A layout: 'Heating Power CAN [kW]' shows no electrical
        # signature at standstill (slope ~0) -> not counted.
        heat = np.zeros(n)
    return ac_w + np.clip(heat, 0.0, None)


def total_aux_power_w(trip: TumTrip, base_load_w: float = LV_BASE_LOAD_W) -> np.ndarray:
    """HVAC load plus a constant low-voltage base load [W]."""
    return trip.aux_power_w + float(base_load_w)


# --------------------------------------------------------------------------- public


def load_tum_trip(path: PathLike, current_sign: str = 'charging', **grade_kwargs) -> TumTrip:
    """Load one ``TripXnn.csv`` file; raises ValueError (file:line) on garbage, and when the
    speed, pack voltage or pack current column holds no value at all.

    ``current_sign``: what + means in the file's current column: 'charging' (the data set's
    convention, flipped here to + = discharging) or 'discharging' (a file saved with the other
    sign: not flipped).  ``grade_kwargs`` are passed to :func:`condition_grade`.
    """
    if current_sign not in ('charging', 'discharging'):
        raise ValueError(f"current_sign must be 'charging' or 'discharging', not {current_sign!r}")
    p = Path(path)
    header, index, data, factor, desc, encoding = _read_table(p)
    n = next(iter(data.values())).size

    def col(key: str, scale: float = 1.0) -> np.ndarray:
        if key not in index:
            return np.full(n, np.nan)
        return data[index[key]] * (scale * factor[key])

    valid = {k: np.isfinite(data[i]) for k, i in index.items()}
    for key, what in _NEEDED.items():
        if not valid[key].any():
            raise ValueError(
                f'{p}: column {header[index[key]]!r} has no value in any of the {n} rows: a trip '
                f'without {what} cannot be imported (nothing would be measured)'
            )

    t = col('time')
    if not np.all(np.isfinite(t)):
        bad = int(np.flatnonzero(~np.isfinite(t))[0]) + 2
        raise ValueError(f"{p}:{bad}: empty/invalid 'Time [s]' cell")
    dt = np.diff(t)
    if np.any(dt <= 0):
        bad = int(np.flatnonzero(dt <= 0)[0]) + 3
        raise ValueError(f"{p}:{bad}: 'Time [s]' is not strictly increasing")

    speed = _ffill(col('speed_kmh')) / 3.6
    speed = np.clip(speed, 0.0, None)
    elev = col('elevation')
    volt = _ffill(col('voltage'))
    # file: + = charging (the data set) -> ours: + = discharging
    curr = (-1.0 if current_sign == 'charging' else 1.0) * _ffill(col('current'))

    # an HVAC column without any value counts as absent (the heater then comes from V*I)
    raw_hvac = {
        k: col(k)
        for k in ('aircon', 'heat_lin', 'heater_v', 'heater_i')
        if k in index and valid[k].any()
    }
    aux = hvac_power_w(raw_hvac, n)
    grade = condition_grade(t, speed, elev, **grade_kwargs)

    ncol = len(header)
    layout = (
        'B'
        if p.stem.upper().startswith('TRIPB')
        else 'A'
        if p.stem.upper().startswith('TRIPA')
        else '?'
    ) + str(ncol)

    return TumTrip(
        name=p.stem,
        time_s=t,
        speed_mps=speed,
        elevation_m=elev,
        grade_rad=grade,
        pack_voltage_v=volt,
        pack_current_a=curr,
        bms_soc=col('soc', 0.01),
        displayed_soc=col('dsoc', 0.01),
        aux_power_w=aux,
        ambient_temperature_c=col('amb_temp'),
        battery_temperature_c=col('batt_temp'),
        motor_torque_nm=col('torque'),
        requested_heating_w=col('heat_req') if 'heat_req' in index else None,
        layout=layout,
        path=str(p),
        valid=valid,
        columns=desc,
        encoding=encoding,
        current_sign=current_sign,
    )


def hvac_valid(trip: TumTrip) -> np.ndarray:
    """True where every HVAC column the rule of :func:`hvac_power_w` uses held a value
    (elsewhere ``aux_power_w`` is forward-filled, not measured).  A column without any value
    counts as absent, as in :func:`load_tum_trip`; a layout with heater columns none of which
    has a value has an unknown heater (False everywhere)."""
    v = trip.valid
    n = len(trip)
    has = {k: m for k, m in v.items() if m.any()}
    ok = has['aircon'].copy() if 'aircon' in has else np.full(n, 'aircon' not in v)
    if 'heat_lin' in has:
        ok &= has['heat_lin']
    elif 'heater_v' in has and 'heater_i' in has:
        ok &= has['heater_v'] & has['heater_i']
    elif any(k in v for k in ('heat_lin', 'heater_v', 'heater_i')):
        ok[:] = False
    return ok


@dataclass(frozen=True)
class CurrentSignCheck:
    """The current's sign against the drive: of the pack energy while the car accelerates
    (``accel_s`` seconds at > 0.5 m/s^2 above 2 m/s, measured V and I only), the share that is
    discharge: ``ratio`` = sum(P dt) / sum(|P| dt), +1 = all discharge (as physics wants: an
    electric car accelerating draws from its pack), -1 = all charge (the sign is flipped)."""

    ratio: float
    accel_s: float
    energy_wh: float

    @property
    def verdict(self) -> str:
        """'ok', 'flipped' (ratio < -0.5), 'unclear' (|ratio| <= 0.5) or 'unchecked' (less
        than 5 s of acceleration)."""
        if self.accel_s < 5.0 or not np.isfinite(self.ratio):
            return 'unchecked'
        if self.ratio < -0.5:
            return 'flipped'
        return 'ok' if self.ratio > 0.5 else 'unclear'


def current_sign_check(trip: TumTrip) -> CurrentSignCheck:
    """Check ``trip.pack_current_a`` (+ = discharging) against the drive (see CurrentSignCheck).
    On the 26 shared trips the ratio is +0.999..+1.000 with 54-334 s of acceleration."""
    t, v = trip.time_s, trip.speed_mps
    if len(trip) < 3:
        return CurrentSignCheck(float('nan'), 0.0, 0.0)
    a = np.gradient(v, t)
    dt = np.gradient(t)
    k = max(1, int(round(1.0 / max(float(np.median(dt)), 1e-3))))
    a = np.convolve(a, np.ones(k) / k, mode='same')  # 1 s moving average
    meas = trip.valid.get('voltage', np.ones(len(trip), bool)) & trip.valid.get(
        'current', np.ones(len(trip), bool)
    )
    m = (a > 0.5) & (v > 2.0) & meas
    pw = trip.pack_voltage_v[m] * trip.pack_current_a[m] * dt[m]
    total = float(np.abs(pw).sum())
    ratio = float(pw.sum() / total) if total > 0 else float('nan')
    return CurrentSignCheck(ratio, float(dt[m].sum()), float(pw.sum() / 3600.0))


_DATE = re.compile(
    r'^(\d{4})[-_](\d{1,2})[-_](\d{1,2})[T_ ](\d{1,2})[-:_](\d{1,2})[-:_](\d{1,2})$'
)


def overview_date(text: str) -> Optional[_dt.datetime]:
    """Overview.csv's ``Date`` (``2019-06-25_13-21-14``; four trips of the data set write
    ``2019_12_08_09-38-26``) as a naive local time (Europe/Berlin); None when it is not one."""
    m = _DATE.match(str(text).strip())
    if not m:
        return None
    try:
        return _dt.datetime(*(int(g) for g in m.groups()))
    except ValueError:
        return None


def berlin_epoch(local: _dt.datetime) -> Tuple[float, str]:
    """(epoch s, zone) of a naive Europe/Berlin local time (the data set's clock); without a tz
    database the EU summer-time rule (CEST from the last Sunday of March, 02:00, to the last
    Sunday of October, 03:00 local time)."""
    try:
        from zoneinfo import ZoneInfo

        return local.replace(tzinfo=ZoneInfo('Europe/Berlin')).timestamp(), 'Europe/Berlin'
    except Exception:  # noqa: BLE001 - no tz database

        def last_sunday(month):
            d = _dt.datetime(local.year, month, 31)
            return d - _dt.timedelta(days=(d.weekday() + 1) % 7)

        start = last_sunday(3) + _dt.timedelta(hours=2)
        summer = start <= local < last_sunday(10) + _dt.timedelta(hours=3)
        off = _dt.timedelta(hours=2 if summer else 1)
        zone = 'UTC+2 (CEST)' if summer else 'UTC+1 (CET)'
        return local.replace(tzinfo=_dt.timezone(off)).timestamp(), zone


def list_tum_trips(root: PathLike) -> List[Path]:
    """Sorted ``Trip*.csv`` files in ``root`` (Overview.csv excluded)."""
    r = Path(root)
    if not r.is_dir():
        return []
    return sorted(q for q in r.glob('Trip*.csv') if q.is_file())


def load_overview(root_or_file: PathLike) -> Dict[str, Dict[str, str]]:
    """Overview.csv as {trip name: {column: raw string}} (comma-separated file)."""
    import csv

    p = Path(root_or_file)
    if p.is_dir():
        p = p / 'Overview.csv'
    text, _enc = _decode(p.read_bytes(), p)
    rows = list(csv.reader(io.StringIO(text, newline='')))
    if not rows:
        raise ValueError(f'{p}:1: empty overview file')
    hdr = [h.strip() for h in rows[0]]
    out: Dict[str, Dict[str, str]] = {}
    for _ln, row in enumerate(rows[1:], start=2):
        if not row or not row[0].strip():
            continue
        out[row[0].strip()] = {
            h: (row[i].strip() if i < len(row) else '') for i, h in enumerate(hdr) if h
        }
    return out


#: the spellings of Overview.csv's ``Date`` column (66 of the 70 rows use the first;
#: TripB03-B06 the second, ``2019_12_08_09-38-26``)
OVERVIEW_DATE_FORMATS = ('%Y-%m-%d_%H-%M-%S', '%Y_%m_%d_%H-%M-%S')


def parse_overview_date(text: str):
    """Overview.csv's ``Date`` (local time, naive ``datetime``) in either of its spellings
    (``OVERVIEW_DATE_FORMATS``); ValueError otherwise."""
    import datetime as _dt

    s = str(text).strip()
    for fmt in OVERVIEW_DATE_FORMATS:
        try:
            return _dt.datetime.strptime(s, fmt)
        except ValueError:
            pass
    raise ValueError(f'unreadable Overview.csv Date {text!r} (expected e.g. 2019-06-25_13-21-14)')


def measured_energy_wh(trip: TumTrip) -> float:
    """Integral of V*I dt [Wh], discharge positive (trapezoid; NaNs skipped)."""
    p = trip.battery_power_w
    seg = 0.5 * (p[1:] + p[:-1]) * np.diff(trip.time_s)
    return float(np.nansum(seg) / 3600.0)


def coulomb_ah(trip: TumTrip) -> float:
    """Integral of I dt [Ah], discharge positive."""
    i = trip.pack_current_a
    seg = 0.5 * (i[1:] + i[:-1]) * np.diff(trip.time_s)
    return float(np.nansum(seg) / 3600.0)


def distance_km(trip: TumTrip) -> float:
    """Distance from the speed integral [km]."""
    return float(trip.distance_m[-1] / 1000.0)
