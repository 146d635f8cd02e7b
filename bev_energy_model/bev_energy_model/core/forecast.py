"""Energy forecast of the rest of a drive: the online chain to a checkpoint, then the road ahead.

For each checkpoint (a fraction of the drive's distance) :func:`forecast_trip` runs, over the
samples up to the checkpoint only, the online chain of the core - the reference backward model
(``simulate``, causal: row k depends on samples <= k only), the load calibration
(``core.calibration``, fed the measured ``V*I``) and the SOC EKF (``core.ekf``, fed the measured
V, I and battery temperature) - and then predicts the rest of the drive from the remaining logged
speed and grade only (``route actual``).  It never reads a measured current, voltage, SoC, HVAC
or aux power after the checkpoint: the aux draw ahead is what the chain believes at the
checkpoint (:class:`HvacBelief` + the LV base load + the calibration's unlogged draw).  One pass
over the drive with snapshots at the checkpoints gives exactly the state that stopping at each
checkpoint would (every stage is causal; ``tests/core/test_forecast.py`` checks it on a truncated
drive).

Prediction (battery terminal energy from the checkpoint to the end, + = discharge)::

    E = sum(P_b dt) of simulate(calibration.vehicle(preset), t, v, grade, aux ahead)
        + rolling_cold(d) * Phi_cold + (decaying aux start-up is in aux ahead)
        - g_bar M g h                                   (the height error at the checkpoint)

``route='plan'`` (``bev forecast --route plan``): the rest is predicted from the plan of what is
left (``core.route.plan_from_trace``: per segment length, elevations, mean speed and stops, not
the trace) driven as ``core.route``'s synthetic speed profile by ``core.arrival.ArrivalEstimator``
(the same terms as below, plus the plan-to-profile price in the bounds); the JSON contract is the
same.

``--no-calibration`` (``calibrate=False``) is the same chain with the preset's parameters and no
unlogged draw (the prior, i.e. open loop).  The end SOC starts at the checkpoint's SOC (below)
and follows the predicted current of the calibrated chain (basis: the vehicle's
``capacity_ah``; for the TUM car 61.8 Ah, the basis of the log's ``SoC [%]``).

SOC basis (``ForecastConfig.soc_basis``, ``bev forecast --soc-basis``): the SOC a driver will see
on arrival is the one the car's BMS reports.  Where the drive carries the BMS's SoC up to the
checkpoint (the TUM log's ``SoC [%]`` column, an imported bag's ``reference/bms_soc``), the end
SOC starts from its last reading at or before the checkpoint (carried to the checkpoint by a
coulomb count of the measured current; a reading older than ``bms_max_age_s`` is none), with
``bms_soc_std`` as its 1 sigma: ``soc_basis`` 'bms' in the output.  Else, or with 'ekf', it
starts from the SOC EKF's estimate, with the EKF's variance.  The two differ: on the shared TUM
trips a coulomb count of the measured current from the BMS's first reading stays within 0.1
point of the BMS over a whole drive, while the EKF's estimate (a voltage-model estimate from a
cold start) sits up to 4-5 points from it on cold trips (``validate_ekf.py``, issue 15's note) -
an offset that a forecast of the BMS's SoC on arrival would carry to the end.  The EKF's
estimate is reported beside it (``ekf_soc_at_checkpoint``); nothing after the checkpoint is read.

Bounds (``confidence``, default 90 %): the forecast's variance is the sum of
* the calibration's: ``J P J^T`` with ``J = dE/dx`` over the remaining drive (rolling, aero, aux,
  transients, the height error now);
* what can change ahead: the road-load and aux random walks of the calibration over the remaining
  distance / time, an independent height error at the end (``height_std_m``), the HVAC belief's
  error (``hvac_std_w`` x remaining time);
* the model's residual error, ``model_rel_std`` x E (measured on the fit trips,
  ``validate/validate_forecast.py``);
and the end SOC's adds the variance of the SOC at the checkpoint (the BMS's or the EKF's).

HVAC ahead (:class:`HvacBelief`): the measured HVAC power now (an EMA over ``now_time_s``) relaxes
with the cabin's time constant towards the steady demand of the ambient temperature,
``heat_w_per_k * (setpoint - T_amb)+ + cool_w_per_k * (T_amb - setpoint)+`` - a warm-up heater or
a pull-down A/C does not run at full power for the rest of the drive.  Its four constants are
fitted on the fit trips (``validate_forecast.py --part hvac``).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import math
from typing import Dict, List, Optional, Sequence

import numpy as np

from .calibration import (
    BATTERY_LIMIT_BITS,
    Calibration,
    CalibrationConfig,
    ChainGain,
    run_calibration,
)
from .ekf import EkfConfig, SocEkf, config_for_vehicle, run_ekf
from .model import simulate
from .range_estimator import CHARGING_STANDSTILL_MPS
from .trip_data import HvacBelief, TripData, ema
from .vehicle import VehicleParams

__all__ = [
    'TripData',
    'HvacBelief',
    'ForecastConfig',
    'Checkpoint',
    'Prediction',
    'predict_energy',
    'TripForecast',
    'TUM_EKF_CONFIG',
    'TUM_TEST_MASS_KG',
    'SOC_BASES',
    'StartSoc',
    'bms_soc_at',
    'start_soc',
    'checkpoint_indices',
    'forecast_trip',
    'history_forecast_wh',
    'measured_energy_after_wh',
    'ema',
]

#: The TUM test car as driven: 1195 kg DIN kerb weight + 2 x 75 kg occupants + ~25 kg logging
#: equipment (ASSUMED; validate/validate_tum.py TEST_CAR, a test keeps the two equal).  The
#: default mass of ``bev forecast`` (the TUM trips are its input).
TUM_TEST_MASS_KG = 1370.0

#: The EKF settings for the TUM i3 pack with presets/tum_i3_battery_identified.yaml: the EKF's own
#: real-pack calibration (core/ekf/battery_calibration.py, identified and validated by
#: validate/validate_ekf.py, whose REAL_CFG is this; a test keeps the two equal).
TUM_EKF_CONFIG = config_for_vehicle('tum_i3_battery_identified')

#: the values of ``ForecastConfig.soc_basis``
SOC_BASES = ('auto', 'bms', 'ekf')


@dataclass(frozen=True)
class ForecastConfig:
    """Settings of :func:`forecast_trip` (provenance in the comments)."""

    calibration: CalibrationConfig = CalibrationConfig()
    ekf: EkfConfig = TUM_EKF_CONFIG
    hvac: HvacBelief = HvacBelief()
    base_load_w: float = 430.0  # LV base load ahead [W] (= core.tum.LV_BASE_LOAD_W)
    confidence: float = 0.9  # two-sided probability of the bounds
    hvac_std_w: float = 270.0  # 1 sigma of the HVAC belief's mean error ahead [W] (fit trips)
    model_rel_std: float = 0.067  # 1 sigma residual model error, relative to E (fit trips)
    drift_ahead: bool = True  # the calibration's road-load and aux random walks over the
    #                           distance and time ahead count in the bounds (False: a world
    #                           whose road load and aux stay constant, e.g. a simulation)
    ekf_init_current_a: float = 5.0  # |I| below this: the first such voltage gives the EKF's
    #                                  start SOC by OCV inversion (else the first sample's)
    # the SOC the end SOC starts from (see the module doc, "SOC basis"): 'auto' = the BMS's
    # reported SoC where the drive has one up to the checkpoint, else the EKF's; 'bms' = the
    # BMS's or an error; 'ekf' = the EKF's always
    soc_basis: str = 'auto'
    # 1 sigma of the BMS SoC as the basis [1]: its resolution (0.01-0.05 points in the TUM logs)
    # and its drift from a coulomb count of the measured current over a drive (the largest
    # over a drive: 0.08 median / 0.11 worst point on the fit trips; held-out TripB02 4.4 -
    # its first ~200 s, validate_tum.py's note - and A06 1.9; validate_forecast.py --part real)
    bms_soc_std: float = 0.002
    bms_max_age_s: float = 600.0  # a BMS reading older than this at the checkpoint is none [s]

    def __post_init__(self):
        if self.soc_basis not in SOC_BASES:
            raise ValueError(
                f'ForecastConfig.soc_basis must be one of {SOC_BASES}, got {self.soc_basis!r}'
            )
        for name in ('bms_soc_std', 'bms_max_age_s'):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f'ForecastConfig.{name} must be finite and >= 0, got {v!r}')


@dataclass
class Checkpoint:
    """One checkpoint's forecast (``as_dict`` = the JSON contract of ``bev forecast``)."""

    fraction: float
    index: int
    time_s: float
    distance_m: float
    remaining_distance_m: float
    remaining_time_s: float
    predicted_energy_wh: float
    predicted_energy_lower_wh: float
    predicted_energy_upper_wh: float
    predicted_end_soc: float
    predicted_end_soc_lower: float
    predicted_end_soc_upper: float
    soc_at_checkpoint: float
    soc_std_at_checkpoint: float
    energy_std_wh: float
    aux_ahead_mean_w: float
    calibration: Dict[str, object]
    parts_wh: Dict[str, float] = field(default_factory=dict)
    #: what ``soc_at_checkpoint`` (the end SOC's start) is: 'bms' (the BMS's reported SoC) or
    #: 'ekf' (the SOC EKF's estimate); the EKF's estimate is kept beside it either way
    soc_basis: str = 'ekf'
    ekf_soc_at_checkpoint: float = math.nan
    ekf_soc_std_at_checkpoint: float = math.nan

    def as_dict(self) -> Dict[str, object]:
        return {
            'fraction': self.fraction,
            'time_s': self.time_s,
            'distance_m': self.distance_m,
            'predicted_energy_wh': self.predicted_energy_wh,
            'predicted_energy_lower_wh': self.predicted_energy_lower_wh,
            'predicted_energy_upper_wh': self.predicted_energy_upper_wh,
            'predicted_end_soc': self.predicted_end_soc,
            'predicted_end_soc_lower': self.predicted_end_soc_lower,
            'predicted_end_soc_upper': self.predicted_end_soc_upper,
            'remaining_distance_m': self.remaining_distance_m,
            'remaining_time_s': self.remaining_time_s,
            'soc_at_checkpoint': self.soc_at_checkpoint,
            'soc_std_at_checkpoint': self.soc_std_at_checkpoint,
            'soc_basis': self.soc_basis,
            'ekf_soc_at_checkpoint': self.ekf_soc_at_checkpoint,
            'ekf_soc_std_at_checkpoint': self.ekf_soc_std_at_checkpoint,
            'aux_ahead_mean_w': self.aux_ahead_mean_w,
            'calibration': self.calibration,
        }


@dataclass
class TripForecast:
    """All checkpoints of one drive."""

    trip: str
    calibrated: bool
    vehicle: str
    checkpoints: List[Checkpoint]
    route: str = 'actual'
    #: samples left out because the model's input rules reject them (``TripData.model_accepted``)
    rejected_samples: int = 0

    def as_dict(self) -> Dict[str, object]:
        return {
            'trip': self.trip,
            'route': self.route,
            'rejected_samples': self.rejected_samples,
            'calibrated': self.calibrated,
            'vehicle': self.vehicle,
            'checkpoints': [c.as_dict() for c in self.checkpoints],
        }


def checkpoint_indices(distance_m: np.ndarray, fractions: Sequence[float]) -> List[int]:
    """First sample at or beyond each fraction of the total distance (0 < f < 1)."""
    d = np.asarray(distance_m, dtype=float)
    total = float(d[-1])
    out = []
    for f in fractions:
        if not 0.0 < float(f) < 1.0:
            raise ValueError(f'checkpoint fraction must be in (0, 1), got {f!r}')
        k = int(np.searchsorted(d, float(f) * total, side='left'))
        out.append(min(max(k, 1), len(d) - 2))
    return out


def measured_energy_after_wh(trip: TripData, k: int) -> float:
    """Integral of the measured V*I from sample k to the end [Wh] (trapezoid; NaN steps 0)."""
    p = trip.battery_power_w[k:]
    seg = 0.5 * (p[1:] + p[:-1]) * np.diff(trip.time_s[k:])
    return float(np.nansum(seg) / 3600.0)


def history_forecast_wh(trip: TripData, k: int, charging_power_w: float = 500.0) -> float:
    """History only: the drive's measured Wh/km so far x the remaining distance (the range
    estimator's history consumption without its reference-cycle blend; as there, a step at a
    standstill whose power is below ``-charging_power_w`` is a charger's and left out)."""
    d = trip.distance_m
    p = trip.battery_power_w[: k + 1]
    pe = 0.5 * (p[1:] + p[:-1])
    v = trip.speed_mps[: k + 1]
    if charging_power_w > 0.0:
        still = np.maximum(v[1:], v[:-1]) < CHARGING_STANDSTILL_MPS
        pe = np.where(still & (pe < -charging_power_w), 0.0, pe)
    e = float(np.nansum(pe * np.diff(trip.time_s[: k + 1])) / 3600.0)
    if d[k] <= 0.0:
        return float('nan')
    return e / d[k] * (d[-1] - d[k])


def _ffill(a: np.ndarray, default: float) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    ok = np.isfinite(a)
    if not ok.any():
        return np.full(a.shape, default)
    idx = np.where(ok, np.arange(a.size), 0)
    np.maximum.accumulate(idx, out=idx)
    out = a[idx]
    out[: np.flatnonzero(ok)[0]] = a[ok][0]
    return out


def _ekf_start_soc(ekf_vehicle: VehicleParams, cfg: ForecastConfig, trip: TripData) -> float:
    """SOC from the OCV of the first near-rest voltage (as a BMS at wake-up), temperature
    corrected; the EKF's p0 covers its error."""
    e = SocEkf(ekf_vehicle, cfg.ekf)
    v, i = trip.pack_voltage_v, trip.pack_current_a
    ok = np.flatnonzero(np.isfinite(v) & np.isfinite(i))
    if not ok.size:
        return float(ekf_vehicle.soc_initial)
    rest = ok[np.abs(i[ok]) < cfg.ekf_init_current_a]
    k = int(rest[0]) if rest.size else int(ok[0])
    tb = trip.battery_temperature_c[k]
    ocv = float(v[k]) - e.ocv_temperature_offset(float(tb) if math.isfinite(tb) else None)
    if not rest.size:
        ocv += float(i[k]) * float(ekf_vehicle.r_dchg_ohm[0])
    return min(1.0, max(0.0, e.soc_from_ocv(ocv)))


@dataclass(frozen=True)
class StartSoc:
    """The SOC a checkpoint's end SOC starts from (see the module doc, "SOC basis")."""

    soc: float
    var: float
    basis: str  # 'bms' or 'ekf'
    ekf_soc: float
    ekf_var: float


def bms_soc_at(trip: TripData, k: int, capacity_ah: float, max_age_s: float) -> Optional[float]:
    """The BMS's reported SoC at sample ``k`` [1]: its last valid reading (finite, in [0, 1]) at
    or before ``k``, carried to ``k`` by a coulomb count of the measured current since it (a
    missing current counts 0 A), within [0, 1] (a count past full or empty - a charge going on
    while the readings stopped - ends there, as the pack does); None when there is no reading
    within ``max_age_s`` before ``k``.  Reads nothing after ``k``."""
    soc = np.asarray(trip.bms_soc[: k + 1], dtype=float)
    ok = np.flatnonzero(np.isfinite(soc) & (soc >= 0.0) & (soc <= 1.0))
    if not ok.size:
        return None
    j = int(ok[-1])
    t = trip.time_s
    if not t[k] - t[j] <= max_age_s:
        return None
    if j == k:
        return float(soc[j])
    i = np.nan_to_num(np.asarray(trip.pack_current_a[j : k + 1], dtype=float))
    q_as = float(np.sum(0.5 * (i[1:] + i[:-1]) * np.diff(t[j : k + 1])))
    return min(1.0, max(0.0, float(soc[j]) - q_as / (3600.0 * capacity_ah)))


def start_soc(
    trip: TripData, k: int, ekf: Dict[str, np.ndarray], vehicle: VehicleParams, cfg
) -> StartSoc:
    """The start of the end SOC at checkpoint ``k`` by ``cfg.soc_basis`` (ValueError for 'bms'
    without a BMS reading)."""
    e, ev = float(ekf['soc'][k]), max(float(ekf['soc_variance'][k]), 0.0)
    if cfg.soc_basis != 'ekf':
        b = bms_soc_at(trip, k, vehicle.capacity_ah, cfg.bms_max_age_s)
        if b is not None:
            return StartSoc(b, cfg.bms_soc_std**2, 'bms', e, ev)
        if cfg.soc_basis == 'bms':
            raise ValueError(
                f'{trip.name}: no BMS SoC within {cfg.bms_max_age_s:g} s before the checkpoint '
                f'at {trip.time_s[k] - trip.time_s[0]:.1f} s (soc basis bms)'
            )
    return StartSoc(e, ev, 'ekf', e, ev)


def forecast_trip(
    vehicle: VehicleParams,
    trip: TripData,
    fractions: Sequence[float] = (0.2, 0.4, 0.6),
    calibrate: bool = True,
    config: ForecastConfig = ForecastConfig(),
    ekf_vehicle: Optional[VehicleParams] = None,
    route: str = 'actual',
    segment_m: float = 500.0,
    profile=None,
) -> TripForecast:
    """The forecast at each checkpoint (see the module doc).  ``vehicle``: the energy model's
    preset (its ``capacity_ah`` is the SOC basis); ``ekf_vehicle``: the EKF's battery tables
    (default ``vehicle``).  ``route='plan'``: the rest of the drive is predicted from the plan of
    what is left (``core.route.plan_from_trace`` with ``segment_m``: its segments' lengths,
    elevations, mean speeds and stops, not the trace) through ``core.arrival.ArrivalEstimator``
    with the checkpoint's calibration, SOC and HVAC belief (``profile``: a
    ``core.route.ProfileConfig``, default its defaults).  The drive is the one the model node
    models: samples its input rules reject (a glitch of the speed signal) are left out of the
    whole forecast, as counted in ``rejected_samples`` (``TripData.model_accepted``)."""
    if route not in ('actual', 'plan'):
        raise ValueError(f"route must be 'actual' or 'plan', got {route!r}")
    trip, rejected = trip.model_accepted()
    ekf_vehicle = vehicle if ekf_vehicle is None else ekf_vehicle
    ks = checkpoint_indices(trip.distance_m, fractions)
    t, v, th = trip.time_s, trip.speed_mps, trip.grade_rad
    tb = _ffill(trip.battery_temperature_c, 25.0)
    # ---- the online chain (causal), one pass with snapshots at the checkpoints
    soc0 = _ekf_start_soc(ekf_vehicle, config, trip)
    ref = simulate(
        vehicle,
        t,
        v,
        grade_rad=th,
        aux_power_w=trip.aux_power_w,
        soc0=soc0,
        battery_temperature_c=tb,
    )
    if calibrate:
        cal_run = run_calibration(vehicle, ref, trip.battery_power_w, config.calibration, ks)
    last = max(ks)
    ekf = run_ekf(
        ekf_vehicle,
        config.ekf,
        t[: last + 1],
        np.nan_to_num(trip.pack_current_a[: last + 1]),
        trip.pack_voltage_v[: last + 1],
        soc0,
        current_measured=np.isfinite(trip.pack_current_a[: last + 1]),
        temperature_c=tb[: last + 1],
    )
    gain = ChainGain(vehicle)
    zq = _normal_quantile(0.5 * (1.0 + config.confidence))
    hv_now = config.hvac.now_series(t, trip.hvac_power_w)
    cps = []
    planner = _Planner(vehicle, config, segment_m, profile) if route == 'plan' else None
    for f, k in zip(fractions, ks):
        cal = cal_run.snapshots[k] if calibrate else _prior_calibration(vehicle, config, ref, k)
        s0 = start_soc(trip, k, ekf, vehicle, config)
        if planner is not None:
            cps.append(planner.predict(trip, k, float(f), cal, s0, tb, calibrate, hv_now[k]))
            continue
        cps.append(
            _predict(
                vehicle,
                trip,
                k,
                float(f),
                cal,
                s0,
                tb,
                gain,
                config,
                zq,
                calibrate,
                float(hv_now[k]),
            )
        )
    return TripForecast(trip.name, calibrate, vehicle.name, cps, route, rejected)


class _Planner:
    """``route='plan'``: the plan of what is left, through the arrival estimator."""

    def __init__(self, vehicle, config, segment_m, profile):
        from .arrival import ArrivalConfig, ArrivalEstimator
        from .route import ProfileConfig

        prof = ProfileConfig() if profile is None else profile
        self.segment_m = float(segment_m)
        self.est = ArrivalEstimator(vehicle, ArrivalConfig(forecast=config, profile=prof))
        self.cfg = config

    def predict(self, trip, k, frac, cal, s0, tb, calibrated, hv_now) -> Checkpoint:
        from .route import plan_from_trace

        t, v = trip.time_s, trip.speed_mps
        plan = plan_from_trace(
            t[k:], v[k:], trip.grade_rad[k:], self.segment_m, plan_id=f'{trip.name}@{k}'
        )
        soc_k, soc_var = s0.soc, s0.var
        self.est.set_plan(plan, soc_k, cal, float(v[k]), float(tb[k]), calibrated)
        amb = self.cfg.hvac.ambient_now(t, trip.ambient_temperature_c, k)
        r = self.est.estimate(0.0, soc_k, soc_var, cal, hv_now, amb, calibrated)
        d = trip.distance_m
        return Checkpoint(
            fraction=frac,
            index=int(k),
            time_s=float(t[k] - t[0]),
            distance_m=float(d[k]),
            remaining_distance_m=float(d[-1] - d[k]),
            remaining_time_s=r.time_to_go_s,
            predicted_energy_wh=r.energy_to_go_wh,
            predicted_energy_lower_wh=r.energy_to_go_lower_wh,
            predicted_energy_upper_wh=r.energy_to_go_upper_wh,
            predicted_end_soc=r.soc_at_arrival,
            predicted_end_soc_lower=r.soc_at_arrival_lower,
            predicted_end_soc_upper=r.soc_at_arrival_upper,
            soc_at_checkpoint=soc_k,
            soc_std_at_checkpoint=math.sqrt(max(soc_var, 0.0)),
            energy_std_wh=r.energy_std_wh,
            aux_ahead_mean_w=r.aux_ahead_mean_w,
            calibration=cal.as_dict(),
            parts_wh={
                'segments': float(len(plan)),
                'profile_time_s': r.time_to_go_s,
                **{f'std_{n}': x for n, x in r.std_parts_wh.items()},
            },
            **_soc_fields(s0),
        )


def _soc_fields(s0: StartSoc) -> Dict[str, object]:
    return dict(
        soc_basis=s0.basis,
        ekf_soc_at_checkpoint=s0.ekf_soc,
        ekf_soc_std_at_checkpoint=math.sqrt(s0.ekf_var),
    )


def _prior_calibration(vehicle, config, ref, k) -> Calibration:
    """Open loop: the preset (reference values, no unlogged draw) with the prior's covariance."""
    from .calibration import LoadCalibrator

    c = LoadCalibrator(vehicle, config.calibration)
    c.x = c.ref.copy()
    d = float(np.sum((ref.wheel_speed_radps * vehicle.wheel_radius_m * ref.dt_s)[: k + 1]))
    c.dist_total = d
    c.time_total = float(ref.time_s[k] - ref.time_s[0])
    return c.calibration()


def _normal_quantile(p: float) -> float:
    from statistics import NormalDist

    return NormalDist().inv_cdf(p)


@dataclass
class Prediction:
    """The energy and SOC of a future speed trace (:func:`predict_energy`); std are 1 sigma."""

    energy_wh: float  # battery terminal energy over the trace [Wh], + = discharge
    energy_std_wh: float
    end_soc: float  # [1], on the basis of the vehicle's capacity_ah
    end_soc_std: float
    remaining_distance_m: float
    remaining_time_s: float
    aux_ahead_mean_w: float
    parts_wh: Dict[str, float]


def predict_energy(
    vehicle: VehicleParams,
    calibration: Calibration,
    time_s,
    speed_mps,
    grade_rad,
    hvac_ahead_w,
    soc0: float,
    soc_var: float = 0.0,
    battery_temperature_c: Optional[float] = None,
    config: Optional[ForecastConfig] = None,
    calibrated: bool = True,
    gain: Optional[ChainGain] = None,
) -> Prediction:
    """Energy and end SOC of driving the trace ``time_s``/``speed_mps``/``grade_rad`` (sample 0 =
    now) with ``calibration`` (a snapshot: its corrections, transients' clocks and covariance),
    the HVAC power believed ahead ``hvac_ahead_w`` (scalar or one value per sample; the LV base
    load and the calibration's unlogged draw are added here) and the SOC now (``soc0``,
    ``soc_var``).  ``calibrated=False``: the preset as it is (open loop; the calibration only
    gives the prior covariance).  The API a range estimator can call with a reference cycle as
    the trace (see the module doc for the terms of the variance)."""
    cfg = ForecastConfig() if config is None else config
    cal = calibration
    gain = ChainGain(vehicle) if gain is None else gain
    t = np.asarray(time_s, dtype=float)
    v = np.asarray(speed_mps, dtype=float)
    th = np.broadcast_to(np.asarray(grade_rad, dtype=float), t.shape)
    s_ahead = t - t[0]
    hvac_ahead = np.broadcast_to(np.asarray(hvac_ahead_w, dtype=float), t.shape)
    aux_ahead = hvac_ahead + cfg.base_load_w
    if calibrated:
        aux_ahead = aux_ahead + cal.values.get('aux_w', 0.0)
        if 'aux_start_w' in cal.values:
            ts = cal.time_since_start_s + s_ahead
            aux_ahead = aux_ahead + cal.values['aux_start_w'] * np.exp(-ts / cal.start_time_s)
    aux_ahead = np.maximum(aux_ahead, 0.0)
    veh_c = cal.vehicle(vehicle) if calibrated else vehicle
    L = cfg.calibration.prior_length_km * 1000.0
    if calibrated and L > 0:
        # the learned deviation relaxes towards the prior ahead: the mean factor over the rest
        S = float(np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(t)))
        w = L / S * (1.0 - math.exp(-S / L)) if S > 0 else 1.0
        from .calibration import calibrated_vehicle

        veh_c = calibrated_vehicle(
            vehicle,
            1.0 + w * (cal.rolling - 1.0),
            1.0 + w * (cal.aero - 1.0),
            1.0 + w * (cal.mass - 1.0),
        )
    # the SOC window opened: a drive needing more than the charge above soc_min is the energy
    # it needs (and the SOC it would take below empty), not where the window clamps the chain
    res = simulate(
        replace(veh_c, soc_min=-10.0, soc_max=10.0),
        t,
        v,
        grade_rad=th,
        aux_power_w=aux_ahead,
        soc0=soc0,
        battery_temperature_c=battery_temperature_c,
    )
    dt = res.dt_s
    e_chain = float(np.dot(res.battery_power_w, dt))  # J
    # sensitivities over the trace (at the calibrated operating point)
    g = gain.v(
        res.motor_speed_radps, res.motor_torque_nm, res.wheel_power_demand_w, res.mode, res.limits
    )
    vm = res.wheel_speed_radps * vehicle.wheel_radius_m
    gvd = g * vm * dt
    d_ahead = np.cumsum(vm * dt)
    k_r = cal.rolling if calibrated else 1.0
    k_a = cal.aero if calibrated else 1.0
    k_m = cal.mass if calibrated else 1.0
    # forces of the calibrated run divided back to the preset's (the regressors' basis)
    fr = res.rolling_force_n / max(k_r, 1e-9)
    fa = res.aero_force_n / max(k_a, 1e-9)
    names = cal.names
    vals = cal.values
    J = np.zeros(len(names))
    ix = {n: i for i, n in enumerate(names)}
    J[ix['rolling']] = float(np.dot(gvd, fr))
    J[ix['aero']] = float(np.dot(gvd, fa))
    free = (res.limits & BATTERY_LIMIT_BITS) == 0  # where the battery power follows the aux
    J[ix['aux_w']] = float(np.sum(dt[free]))
    if 'mass' in ix:
        J[ix['mass']] = float(np.dot(gvd, res.inertia_force_n + res.grade_force_n)) / k_m
    e_lin = 0.0
    if 'rolling_cold' in ix:
        dec = np.exp(-(cal.distance_since_start_m + d_ahead) / max(cal.cold_length_m, 1e-9))
        J[ix['rolling_cold']] = float(np.dot(gvd * fr, dec))
        e_lin += vals['rolling_cold'] * J[ix['rolling_cold']] if calibrated else 0.0
    if 'aux_start_w' in ix:
        ts = cal.time_since_start_s + s_ahead[1:]
        J[ix['aux_start_w']] = float(np.dot(np.exp(-ts / cal.start_time_s), (dt * free)[1:]))
        # (already in aux_ahead through the calibration's start-up draw)
    mov = res.mode != 0
    gbar = float(np.mean(g[mov])) if mov.any() else 0.0
    Mg = vehicle.mass_kg * vehicle.gravity_mps2
    if 'height_m' in ix:
        J[ix['height_m']] = -gbar * Mg
        if calibrated:
            e_lin += -gbar * Mg * vals['height_m']
    e_total = e_chain + e_lin
    # ---- variance [J^2]
    var = float(J @ cal.cov() @ J)
    c = cfg.calibration
    s_rem = float(d_ahead[-1]) if d_ahead.size else 0.0
    t_rem = float(s_ahead[-1])
    if cfg.drift_ahead:
        q_road = c.road_q_per_km * s_rem / 1000.0
        var += q_road / 3.0 * (J[ix['rolling']] ** 2 + J[ix['aero']] ** 2)  # a random walk's mean
        var += c.aux_q_w2_per_s * t_rem**3 / 3.0
    if 'height_m' in ix:
        var += (gbar * Mg * c.height_std_m) ** 2
    var += (cfg.hvac_std_w * t_rem) ** 2
    var += (cfg.model_rel_std * e_total) ** 2
    wh = 1.0 / 3600.0
    sd_wh = math.sqrt(max(var, 0.0)) * wh
    # ---- end SOC: the chain's coulomb count, plus the linear terms at the chain's Ah/Wh
    # (from the charge drawn: the SOC the model reports stops at 0, the charge does not)
    soc_chain = soc0 - float(np.dot(res.battery_current_a, dt)) / (3600.0 * vehicle.capacity_ah)
    e_chain_wh = e_chain * wh
    if abs(e_chain_wh) > 1.0:
        dsoc_per_wh = (soc0 - soc_chain) / e_chain_wh
    else:
        dsoc_per_wh = 1.0 / (float(np.mean(vehicle.ocv_v)) * vehicle.capacity_ah)
    return Prediction(
        energy_wh=e_total * wh,
        energy_std_wh=sd_wh,
        end_soc=soc_chain - dsoc_per_wh * e_lin * wh,
        end_soc_std=math.sqrt(max(soc_var, 0.0) + (dsoc_per_wh * sd_wh) ** 2),
        remaining_distance_m=s_rem,
        remaining_time_s=t_rem,
        aux_ahead_mean_w=float(np.mean(aux_ahead)),
        parts_wh={'chain': e_chain_wh, 'linear': e_lin * wh},
    )


def _predict(vehicle, trip, k, frac, cal, s0, tb, gain, cfg, zq, calibrated, hv_now):
    s_ahead = trip.time_s[k:] - trip.time_s[k]
    hv = cfg.hvac
    amb = hv.ambient_now(trip.time_s, trip.ambient_temperature_c, k)
    soc_k, soc_var = s0.soc, s0.var
    pr = predict_energy(
        vehicle,
        cal,
        trip.time_s[k:],
        trip.speed_mps[k:],
        trip.grade_rad[k:],
        hv.ahead_w(hv_now, amb, s_ahead),
        soc_k,
        soc_var,
        float(tb[k]),
        cfg,
        calibrated,
        gain,
    )
    d = trip.distance_m
    return Checkpoint(
        fraction=frac,
        index=int(k),
        time_s=float(trip.time_s[k] - trip.time_s[0]),
        distance_m=float(d[k]),
        remaining_distance_m=float(d[-1] - d[k]),
        remaining_time_s=pr.remaining_time_s,
        predicted_energy_wh=pr.energy_wh,
        predicted_energy_lower_wh=pr.energy_wh - zq * pr.energy_std_wh,
        predicted_energy_upper_wh=pr.energy_wh + zq * pr.energy_std_wh,
        predicted_end_soc=pr.end_soc,
        predicted_end_soc_lower=pr.end_soc - zq * pr.end_soc_std,
        predicted_end_soc_upper=pr.end_soc + zq * pr.end_soc_std,
        soc_at_checkpoint=soc_k,
        soc_std_at_checkpoint=math.sqrt(max(soc_var, 0.0)),
        energy_std_wh=pr.energy_std_wh,
        aux_ahead_mean_w=pr.aux_ahead_mean_w,
        calibration=cal.as_dict(),
        parts_wh=pr.parts_wh,
        **_soc_fields(s0),
    )
