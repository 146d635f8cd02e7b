"""Settings of the online load calibration (:class:`CalibrationConfig`); see the package doc."""

from __future__ import annotations

from dataclasses import dataclass, fields
import math

#: every state a calibration can have, in state-vector order
CALIBRATION_NAMES = (
    'rolling',
    'aero',
    'aux_w',
    'mass',
    'rolling_cold',
    'aux_start_w',
    'height_m',
    'height_slope',
    'height_prev_m',
)


@dataclass(frozen=True)
class CalibrationConfig:
    """Settings of :class:`LoadCalibrator` (units in the names; provenance in the comments)."""

    window_s: float = 10.0  # update period: valid samples per window [s]
    # --- priors and physical bounds -----------------------------------------------------------
    # prior means (the preset: factors 1, no unlogged draw); corrections are taken against the
    # preset either way (factor 1 = the preset's value)
    rolling_prior_mean: float = 1.0
    aero_prior_mean: float = 1.0
    mass_prior_mean: float = 1.0
    aux_prior_mean_w: float = 0.0
    # rolling force factor: tyres, road surface (wet, snow), cold: 1 sigma 20 %, range 0.3..3
    rolling_prior_std: float = 0.2
    rolling_min: float = 0.3
    rolling_max: float = 3.0
    # C_d A factor: wind, roof load, open windows: 1 sigma 15 %, range 0.5..2
    aero_prior_std: float = 0.15
    aero_min: float = 0.5
    aero_max: float = 2.0
    # mass factor (inertia and grade forces): load, passengers: 1 sigma 10 %, range 0.7..1.6
    estimate_mass: bool = True
    mass_prior_std: float = 0.1
    mass_min: float = 0.7
    mass_max: float = 1.6
    # unlogged aux draw [W]: base-load spread 300-570 W, unlogged heaters ~1 kW: 1 sigma 500 W
    aux_prior_std_w: float = 500.0
    aux_min_w: float = -2000.0
    aux_max_w: float = 10000.0
    # --- process noise -----------------------------------------------------------------------
    road_q_per_km: float = 1e-4  # random walk of the road-load factors [1^2 per km]
    prior_length_km: float = 0.0  # pull of the road-load factors towards the prior [km]; 0 = none
    aux_q_w2_per_s: float = 15.0  # random walk of aux_w [W^2/s] (1 sigma 230 W per hour)
    aux_prior_time_s: float = 0.0  # pull of aux_w towards 0 [s]; 0 = none
    # --- start-up transients (validate_forecast.py --part startup, fit trips) ---------------
    cold_length_m: float = 3200.0  # decay length of rolling_cold [m]; 0 = no such state
    cold_prior_mean: float = 0.5
    cold_prior_std: float = 0.8
    cold_max: float = 4.0
    start_time_s: float = 450.0  # decay time of aux_start_w [s]; 0 = no such state
    start_prior_mean_w: float = 150.0
    start_prior_std_w: float = 200.0
    start_max_w: float = 3000.0
    # --- GPS height error (fit trips: shaft residual from the logged torque) -----------------
    height_std_m: float = 5.5  # 0 = no height states
    height_corr_length_m: float = 600.0
    # --- measurement noise -------------------------------------------------------------------
    power_noise_w2s: float = 1.0e6  # white power noise density [W^2 s]
    power_rel_w2s: float = 0.065  # power-proportional noise: + this * int P_model^2 dt [s]
    adapt_windows: float = 50.0  # innovation-variance matching of the noise scale; 0 = fixed
    adapt_min: float = 0.01
    adapt_max: float = 1.0e4
    adapt_clip: float = 9.0  # an innovation enters the matching clipped at this * S
    gate_nis: float = 9.0  # NIS above this: down-weighted to it (bounded influence)
    # --- change detection --------------------------------------------------------------------
    change_window: int = 6  # windows in the one-signedness test
    change_threshold: float = 3.0  # |sum z| / sqrt(N) above this = a change; 0 = off
    # a change may also be a hill the GPS height does not show (a slope error of the height
    # states, fading over height_corr_length_m) - a candidate beside the level states
    change_hill: bool = True
    change_inflation: float = 0.5  # on a change: P += jump^2 + this * prior variance
    change_max_prior_sd: float = 2.0  # 1 sigma of a jump's prior [prior std of the state]
    # --- what a measured sample is ------------------------------------------------------------
    # False: an instantaneous sample (a real sensor): the step's energy is the trapezoid of the
    # samples at its two ends (as core.tum.measured_energy_wh integrates).  True: the mean over
    # the step that ends at it (a simulated pack driven by the model's step power, as
    # pack_sim_node: the trapezoid would smear each step into its neighbour, a bias of half a
    # sample that grows as the rate falls: US06 at 1 Hz measured exactly = the model's power
    # read as instantaneous gave an unlogged draw of -560 W, at 10 Hz -60 W)
    step_mean_measurement: bool = False
    # --- input sanity ------------------------------------------------------------------------
    max_abs_power_w: float = 400000.0  # |V*I| above this is a bad sample (skipped, counted)
    # external charging: at a standstill (the model's mode 0) the battery can only discharge
    # (aux draw; a current-sensor bias of 0.5 A is ~200 W), so a measured terminal power below
    # -this is a charger (AC ~2-11 kW, DC up to ~50 kW on the i3): not a load, left out of the
    # calibration like a missing measurement and counted (``Calibration.charging_samples``);
    # without it a charging stop pins the unlogged draw at aux_min_w.  0 = off
    charging_power_w: float = 500.0

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not math.isfinite(v):
                raise ValueError(f'CalibrationConfig.{f.name} must be finite, got {v!r}')
        pos = (
            'window_s',
            'rolling_prior_std',
            'aero_prior_std',
            'mass_prior_std',
            'aux_prior_std_w',
            'cold_prior_std',
            'start_prior_std_w',
            'height_corr_length_m',
            'power_noise_w2s',
            'gate_nis',
            'adapt_min',
            'adapt_clip',
            'max_abs_power_w',
        )
        for name in pos:
            if not getattr(self, name) > 0:
                raise ValueError(f'CalibrationConfig.{name} must be > 0')
        nonneg = (
            'road_q_per_km',
            'aux_q_w2_per_s',
            'prior_length_km',
            'aux_prior_time_s',
            'cold_length_m',
            'start_time_s',
            'height_std_m',
            'power_rel_w2s',
            'adapt_windows',
            'change_threshold',
            'change_inflation',
            'charging_power_w',
        )
        for name in nonneg:
            if not getattr(self, name) >= 0:
                raise ValueError(f'CalibrationConfig.{name} must be >= 0')
        for lo, hi in (
            ('rolling_min', 'rolling_max'),
            ('aero_min', 'aero_max'),
            ('mass_min', 'mass_max'),
            ('aux_min_w', 'aux_max_w'),
            ('adapt_min', 'adapt_max'),
        ):
            if not getattr(self, lo) < getattr(self, hi):
                raise ValueError(f'CalibrationConfig.{lo} must be < {hi}')
        if not (self.rolling_min <= 1.0 <= self.rolling_max and self.aero_min <= 1.0):
            raise ValueError('CalibrationConfig: the preset (factor 1) must lie inside the bounds')
        for mean, lo, hi in (
            ('rolling_prior_mean', 'rolling_min', 'rolling_max'),
            ('aero_prior_mean', 'aero_min', 'aero_max'),
            ('mass_prior_mean', 'mass_min', 'mass_max'),
            ('aux_prior_mean_w', 'aux_min_w', 'aux_max_w'),
        ):
            if not getattr(self, lo) <= getattr(self, mean) <= getattr(self, hi):
                raise ValueError(f'CalibrationConfig.{mean} must lie inside [{lo}, {hi}]')
        if self.change_window < 2:
            raise ValueError('CalibrationConfig.change_window must be >= 2')
