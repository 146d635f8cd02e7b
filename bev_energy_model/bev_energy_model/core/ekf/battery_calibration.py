"""EKF calibrations per battery model: the settings that belong to a vehicle preset's battery.

(Not to be confused with ``core.calibration``, the online load calibration of the energy model:
this module holds fixed, identified settings of the SOC filter.)

The EKF's noise and extension settings describe how well the battery model of a preset matches
its pack.  For the simulated pack (``bmw_i3_2014`` driving core/pack.py, whose truth *is* that
model) the model error is zero and :class:`EkfConfig`'s defaults are right.  For the real TUM i3
(``tum_i3_battery_identified``) the model misses by 0.3-2 V for a whole trip, and the settings
below - identified on the declared fit trips by ``validate/validate_ekf.py --part identify``,
which prints every number used here - are right.  One configuration cannot serve both (measured,
validate_ekf.py): the real pack's error model on the simulated pack widens its 3-sigma band from
+-0.2 to +-4 points (--part sim); the simulated pack's settings on the real trips give a +-0.23
point band that holds the BMS SoC 14 % of the time (NEES ~450; --part designs, design I).

Vehicle presets cannot hold these keys (core/vehicle.py validates its keys), so they live here,
keyed by preset name; :func:`config_for_vehicle` is what a node or command calls.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Dict, Union

from ..vehicle import VehicleParams
from .config import EkfConfig

__all__ = ['BATTERY_CALIBRATIONS', 'config_for_vehicle', 'battery_calibration_of']

#: preset name -> EkfConfig overrides.  Provenance of every value: validate_ekf.py --part
#: identify (fit trips: odd TripA01..A15, TripB05, B11, B18, B32; see that script's FIT).
BATTERY_CALIBRATIONS: Dict[str, Dict[str, object]] = {
    'tum_i3_battery_identified': dict(
        # temperature: Arrhenius of R0 and of the RC branches, dOCV/dT (LS on the fit trips)
        r_activation_k=3500.0,
        rc_activation_k=2000.0,
        rc2_activation_k=4000.0,
        r_temperature_ref_c=25.0,
        ocv_temperature_coeff_v_per_k=-0.0038,
        ocv_temperature_ref_c=25.0,
        # slow polarisation branch (LS)
        rc2_r_ohm=0.0527,
        rc2_tau_s=400.0,
        # error model (leave-one-trip-out residuals of the LS on the fit trips)
        voltage_noise_std_v=0.05,
        voltage_model_std_v=0.0,
        voltage_corr_std_v=0.61,
        voltage_corr_time_s=102.0,
        model_error_std_v=0.64,
        model_error_tau_s=2000.0,
        model_error_activation_k=3500.0,
        rest_model_error_std_v=0.41,
        cold_start_voltage_std_v=0.05,
        cold_start_relax_std_v=0.0,
        cold_start_rest_current_a=20.0,
        # a first sample in use (|I| above the rest current: a log that starts mid-drive) is no
        # at-rest reading: its RC polarisation is unknown, of the scale of the steady state at
        # that current, R f(T) |I| (physics; no fit trip starts above 20 A, so not fitted)
        cold_start_load_whole_current=True,
        cold_start_load_fraction=1.0,
        # the hysteresis an at-rest reading cannot know (which side of it the pack is on after
        # an unknown history): half the split of the rested fit starts' offsets after a charge /
        # a discharge (validate_ekf.py --part identify: 0.25 V at 25 degC from the starts at
        # >= 15 degC), scaled in the cold like R0 (3500 K: the three cold rested fit starts do not
        # resolve a law of their own); x1.8 at 10 degC, x2.4 at 4 degC
        rest_hysteresis_v=0.25,
        rest_hysteresis_activation_k=3500.0,
        unlogged_use_soc_std_per_h=0.01,
        identified_temperature_min_c=3.0,
        identified_temperature_max_c=32.0,
        model_error_widen_per_k=0.1,
        # evidence bound
        max_soc_rate_sigma_per_s=0.05,
        max_soc_rate_per_s=0.0008,
        # ... also before convergence (after a wide cold start the SOC still moves at most 0.8
        # points in 10 s against the coulomb count; no fit trip changes)
        max_soc_rate_always=True,
        # process noise / priors
        q_soc_per_s=1e-10,
        q_r0_scale_per_s=1e-8,
        p0_r0_scale_std=0.1,
        # /diagnostics thresholds of the NIS window mean (300 measurements): with the wander in R
        # as its white-noise equivalent (x 2 tau_c / dt ~ 2000 at 10 Hz) a consistent filter
        # reads ~1e-4 (median 8e-5 on the fit trips); their window mean stays below 0.0026
        # (99.9th percentile 0.0023; validate_ekf.py --part real prints the distribution): WARN
        # above 0.005 (twice every fit trip's maximum), ERROR above 10x that
        nis_window_warn=0.005,
        nis_window_error=0.05,
    ),
}


def battery_calibration_of(vehicle: Union[str, VehicleParams]) -> Dict[str, object]:
    """The EkfConfig overrides for a preset (empty when it has none)."""
    name = vehicle if isinstance(vehicle, str) else vehicle.name
    return dict(BATTERY_CALIBRATIONS.get(name, {}))


def config_for_vehicle(vehicle: Union[str, VehicleParams], **overrides) -> EkfConfig:
    """EkfConfig for a vehicle preset: the defaults, then the preset's calibration, then
    ``overrides`` (e.g. node parameters the user set; a value of None means "not set": the
    calibration's or the default value stays).  Unknown names raise TypeError."""
    given = {k: v for k, v in overrides.items() if v is not None}
    return replace(EkfConfig(**battery_calibration_of(vehicle)), **given)
