"""What the arrival estimator is given and gives (:class:`ArrivalConfig`, :class:`ArrivalResult`)
and the calibration it runs with (:func:`prior_calibration`, :func:`calibration_from_fields`, from
a ModelCalibration's fields), the vehicle of a prediction (:func:`open_soc_window`) and the
cheapest consumption a pack could drive at (:func:`lowest_consumption_wh_per_m`).  No ROS;
:mod:`.arrival` re-exports them."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import math
from typing import Dict, Optional

import numpy as np

from .calibration import (
    Calibration,
    CalibrationConfig,
    LoadCalibrator,
)
from .forecast import ForecastConfig
from .model import simulate
from .route import ProfileConfig
from .vehicle import VehicleParams

_WH = 1.0 / 3600.0


@dataclass(frozen=True)
class ArrivalConfig:
    """Settings of :class:`ArrivalEstimator` (the forecast's error terms and HVAC belief are
    ``forecast``'s, the profile's ``profile``'s: one place for each number)."""

    forecast: ForecastConfig = ForecastConfig()
    profile: ProfileConfig = ProfileConfig()
    min_soc: Optional[float] = None  # SOC treated as empty (None: the vehicle's soc_min)
    relinearize_rolling: float = 0.15  # |rolling - rolling at the last chain run| beyond this
    relinearize_aero: float = 0.15  # ... aero ...
    relinearize_mass: float = 0.1  # ... mass: run the chain over the profile again
    never_factor: float = 1.5  # plans longer than this x the full pack's best range: unreachable
    arrived_m: float = 1.0  # closer to the end than this: arrived


def open_soc_window(vehicle: VehicleParams) -> VehicleParams:
    """The vehicle for a prediction: its SOC window opened (soc_min -10, soc_max 10), so that a
    route needing more than the charge left above soc_min is driven to its end in the chain (the
    energy it needs, the SOC it would take below empty) instead of stopping where the window
    clamps the battery power; every other limit stays."""
    return replace(vehicle, soc_min=-10.0, soc_max=10.0)


def lowest_consumption_wh_per_m(vehicle: VehicleParams) -> float:
    """The vehicle's lowest battery energy per metre on a flat road without aux: a steady
    30 km/h through the backward chain (rolling + aero + drivetrain losses)."""
    v = 30.0 / 3.6
    t = np.arange(0.0, 61.0, 1.0)
    r = simulate(vehicle, t, np.full(t.size, v), aux_power_w=0.0, soc0=0.8)
    e = float(np.dot(r.battery_power_w, r.dt_s)) * _WH
    return max(e / (v * 60.0), 1e-3)


def prior_calibration(
    vehicle: VehicleParams,
    config: Optional[CalibrationConfig] = None,
    distance_since_start_m: float = 0.0,
    time_since_start_s: float = 0.0,
) -> Calibration:
    """The preset prior as a calibration snapshot: every state at its prior mean (the preset's
    road load, no unlogged draw, the prior start-up transients) with the prior covariance, the
    transients' clocks at the given distance / time since the start of the drive."""
    c = LoadCalibrator(vehicle, config)
    c.dist_total = max(float(distance_since_start_m), 0.0)
    c.time_total = max(float(time_since_start_s), 0.0)
    return c.calibration()


def calibration_from_fields(
    fields: Dict[str, float], config: Optional[CalibrationConfig] = None
) -> Calibration:
    """A calibration snapshot from the fields of a ``bev_msgs/ModelCalibration`` (as
    ``Calibration.msg_fields`` names them).  The message carries the current values and stds but
    not the covariance nor the split of the aux offset into its steady and start-up parts: the
    states are taken as independent (the road-load factors' negative correlation is lost, which
    widens the bounds) and the whole aux offset as steady; the cold-start excess decays from now
    over ``cold_length_m`` with a std of the prior's decayed over the distance learned."""
    c = CalibrationConfig() if config is None else config

    def f(key, default=0.0):
        x = fields.get(key, default)
        try:
            x = float(x)
        except (TypeError, ValueError):
            return default
        return x if math.isfinite(x) else default

    names = ['rolling', 'aero', 'aux_w', 'mass']
    vals = {
        'rolling': f('rolling_factor', 1.0),
        'aero': f('aero_factor', 1.0),
        'aux_w': f('aux_offset_w'),
        'mass': f('mass_factor', 1.0),
    }
    std = {
        'rolling': abs(f('rolling_factor_std', c.rolling_prior_std)),
        'aero': abs(f('aero_factor_std', c.aero_prior_std)),
        'aux_w': abs(f('aux_offset_std_w', c.aux_prior_std_w)),
        'mass': abs(f('mass_factor_std', c.mass_prior_std)),
    }
    d_learned = max(f('distance_learned_m'), 0.0)
    if c.cold_length_m > 0:
        names.append('rolling_cold')
        vals['rolling_cold'] = max(f('rolling_cold_excess'), 0.0)
        std['rolling_cold'] = c.cold_prior_std * math.exp(-d_learned / c.cold_length_m)
    if c.height_std_m > 0:
        names.append('height_m')
        vals['height_m'] = f('height_error_m')
        std['height_m'] = abs(f('height_error_std_m', c.height_std_m))
    exc = {
        'rolling': f('rolling_excitation'),
        'aero': f('aero_excitation'),
        'aux_w': f('aux_excitation'),
        'mass': f('mass_excitation'),
    }
    cov = np.diag([std[n] ** 2 for n in names])
    return Calibration(
        names=tuple(names),
        values=vals,
        std=std,
        excitation=exc,
        covariance=tuple(tuple(float(v) for v in row) for row in cov),
        distance_m=d_learned,
        time_s=max(f('time_learned_s'), 0.0),
        distance_since_start_m=0.0,  # the cold excess above is the one now
        time_since_start_s=max(f('time_learned_s'), 0.0),
        cold_length_m=c.cold_length_m,
        start_time_s=c.start_time_s,
        updates=int(max(f('updates'), 0.0)),
        rejected=int(max(f('rejected_windows'), 0.0)),
        changes=int(max(f('changes_detected'), 0.0)),
        invalid=int(max(f('invalid_samples'), 0.0)),
        noise_scale=f('noise_scale', 1.0),
    )


@dataclass
class ArrivalResult:
    """One arrival estimate (energies + = discharge; SOC on the vehicle's capacity basis; std
    are 1 sigma, bounds at ``confidence``).  ``soc_at_arrival`` may be below 0: the SOC the rest
    of the plan needs below empty."""

    status: str  # 'ok' | 'arrived' | 'unreachable'
    message: str
    progress_m: float
    plan_length_m: float
    distance_to_go_m: float
    time_to_go_s: float
    energy_to_go_wh: float
    energy_to_go_lower_wh: float
    energy_to_go_upper_wh: float
    energy_std_wh: float
    soc_now: float
    soc_at_arrival: float
    soc_at_arrival_lower: float
    soc_at_arrival_upper: float
    soc_at_arrival_std: float
    min_soc: float
    probability_arrival: float
    margin_m: float
    confidence: float
    calibrated: bool
    aux_ahead_mean_w: float
    std_parts_wh: Dict[str, float] = field(default_factory=dict)

    def msg_fields(self) -> Dict[str, object]:
        """The numeric fields of ``bev_msgs/ArrivalEstimate`` (header, status, ids aside)."""
        keys = (
            'progress_m',
            'plan_length_m',
            'distance_to_go_m',
            'time_to_go_s',
            'energy_to_go_wh',
            'energy_to_go_lower_wh',
            'energy_to_go_upper_wh',
            'energy_std_wh',
            'soc_now',
            'soc_at_arrival',
            'soc_at_arrival_lower',
            'soc_at_arrival_upper',
            'soc_at_arrival_std',
            'min_soc',
            'probability_arrival',
            'margin_m',
            'confidence',
            'aux_ahead_mean_w',
        )
        out = {k: float(getattr(self, k)) for k in keys}
        p = self.std_parts_wh
        out['std_soc_now_wh'] = float(p.get('soc', 0.0))
        out['std_calibration_wh'] = float(p.get('calibration', 0.0))
        out['std_plan_wh'] = float(p.get('plan', 0.0))
        out['std_other_wh'] = float(p.get('other', 0.0))
        out['calibrated'] = bool(self.calibrated)
        return out


#: the fields of an arrival estimate a summary states (the pipeline's and the report's)
ARRIVAL_SUMMARY_FIELDS = (
    'progress_m',
    'plan_length_m',
    'distance_to_go_m',
    'energy_to_go_wh',
    'energy_to_go_lower_wh',
    'energy_to_go_upper_wh',
    'soc_now',
    'soc_at_arrival',
    'soc_at_arrival_lower',
    'soc_at_arrival_upper',
    'min_soc',
    'probability_arrival',
    'margin_m',
)
