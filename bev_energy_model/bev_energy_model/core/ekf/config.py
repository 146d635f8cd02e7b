"""The SOC EKF's settings (:class:`EkfConfig`: every term of the model in :mod:`.soc_ekf`,
off by default) and the temperature law they use (:func:`arrhenius`).  No ROS."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
import hashlib
import json
import math
from typing import Optional, Tuple

_TK = 273.15


def _chi2_ppf(p: float, dof: float) -> float:
    from scipy.stats import chi2  # local import: only at configuration time

    return float(chi2.ppf(p, dof))


def arrhenius(temperature_c: float, activation_k: float, ref_c: float) -> float:
    """``exp(activation_k * (1/T - 1/T_ref))`` with T in kelvin (1 when activation_k is 0)."""
    if activation_k == 0.0:
        return 1.0
    return math.exp(activation_k * (1.0 / (temperature_c + _TK) - 1.0 / (ref_c + _TK)))


@dataclass(frozen=True)
class EkfConfig:
    """EKF settings.  Units in the names; "per second" noises are variance rates (var/s).
    The defaults are the simulated pack's (exact model); :mod:`.battery_calibration` has a real
    pack's."""

    # --- process noise ---------------------------------------------------------------------
    q_soc_per_s: float = 1e-9  # SOC random walk [1^2/s] (model error not covered below)
    q_vrc_per_s: float = 1e-4  # RC voltage random walk [V^2/s]
    current_noise_std_a: float = 1.0  # white noise of the current sensor, 1 sigma per sample [A]
    current_bias_std_a: float = 0.5  # unknown constant bias of the current sensor, 1 sigma [A]
    current_bias_corr_time_s: float = 1800.0  # the bias enters Q as a random walk of this
    #                                      correlation time: +(bias/(3600 Q))^2 * T_c * dt [1^2]
    model_current_std_a: float = 15.0  # 1 sigma error of a *model* current used when no
    #                                      measurement exists (current_measured=False) [A]
    # --- measurement -----------------------------------------------------------------------
    voltage_noise_std_v: float = 0.5  # voltage sensor noise, 1 sigma [V]
    voltage_model_std_v: float = 0.2  # white model error of the terminal voltage, 1 sigma [V];
    #                                      R = noise^2 + model^2 (+ correlated part below)
    #                                      (+ (R0*model_current_std)^2 for a model current)
    voltage_corr_std_v: float = 0.0  # time-correlated fast model error at T_ref, 1 sigma [V];
    #                                      enters R as sigma^2 * 2 tau / dt (white equivalent),
    #                                      scaled with the temperature like the model error
    voltage_corr_time_s: float = 10.0  # its correlation time tau [s]
    # --- initial uncertainty ---------------------------------------------------------------
    p0_soc_std: float = 0.25  # [1]
    p0_vrc_std_v: float = 2.0  # [V] (v1 and v2)
    p0_r0_scale_std: float = 0.3  # [1] (relative to the R0 table)
    p0_capacity_scale_std: float = 0.1  # [1] (relative, on c = Q_nom / Q)
    # --- augmentation ------------------------------------------------------------------------
    estimate_r0: bool = True  # add s (R0 table scale) to the state
    estimate_capacity: bool = False  # add c = Q_nom / Q to the state
    q_r0_scale_per_s: float = 1e-7  # random walk of s [1^2/s]
    q_capacity_scale_per_s: float = 1e-11  # random walk of c [1^2/s]
    r0_scale_min: float = 0.2
    r0_scale_max: float = 5.0
    capacity_scale_min: float = 0.5  # clamp of c
    capacity_scale_max: float = 2.0
    # --- second (slow) RC branch: diffusion polarisation ---------------------------------------
    rc2_r_ohm: float = 0.0  # R2 at the reference temperature [ohm]; 0 = no v2 state
    rc2_tau_s: float = 400.0  # its time constant [s]
    rc2_consider: bool = False  # v2 as a Schmidt consider state (uncertainty only)
    # --- hysteresis (one-state, throughput driven) ---------------------------------------------
    hysteresis_v: float = 0.0  # H at the reference temperature [V]: voltage H(T) * h,
    #                                      h in [-1, 1]; 0 = no h state
    hysteresis_rate_per_ah: float = 0.5  # gamma [1/Ah]: h -> -sign(I) with e-folding 1/gamma Ah
    hysteresis_activation_k: float = 0.0  # H(T) = H * exp(E (1/T - 1/T_ref)) [K]
    hysteresis_rest_tau_s: float = 86400.0  # relaxation of h towards 0 during a rest [s]
    p0_hysteresis_std: float = 0.6  # prior sigma of h without a state file (unknown history)
    q_hysteresis_per_s: float = 0.0  # random walk of h [1/s]
    # --- slow model error (Gauss-Markov voltage offset b) -------------------------------------
    model_error_std_v: float = 0.0  # sigma_b at the reference temperature [V]; 0 = no b state
    model_error_tau_s: float = 3000.0  # correlation time of b [s]
    model_error_activation_k: float = 0.0  # sigma_b(T) = sigma_b * exp(E (1/T - 1/T_ref)) [K]
    model_error_consider: bool = False  # b as a Schmidt consider state (never estimated)
    identified_temperature_min_c: float = -40.0  # temperature range the calibration holds in
    identified_temperature_max_c: float = 80.0  # [degC]
    model_error_widen_per_k: float = 0.0  # outside it sigma_b and sigma_c grow by this per K
    # --- evidence bound -------------------------------------------------------------------------
    max_soc_rate_sigma_per_s: float = 0.0  # an update moves the SOC at most this many prior
    #                                      sigmas per second (0 = no bound)
    max_soc_rate_per_s: float = 0.0  # ... and, once sigma < convergence_soc_std, at most this
    #                                      [1/s] (0 = no bound)
    max_soc_rate_always: bool = False  # the max_soc_rate_per_s bound before convergence too
    # --- Jacobian / tables ----------------------------------------------------------------------
    ocv_slope_half_width: float = 0.005  # box-smoothing half width of OCV and R0 [1] (the secant)
    ocv_slope_min_v: float = 5.0  # floor of dOCV/dSOC in H [V per unit SOC] (held table edges)
    smoothed_tables: bool = True  # False: h(x) on the raw tables, H with the secant (the filter
    #                                      before issue 15: Jacobian not the derivative of h(x))
    # --- gating / divergence -----------------------------------------------------------------
    gate_probability: float = 0.999  # chi^2(1) gate; 0.999 -> NIS threshold 10.83
    gate_nis: Optional[float] = None  # explicit NIS threshold (overrides gate_probability)
    divergence_window: int = 300  # measurements in the NIS window
    divergence_probability: float = 0.999  # window mean bound: chi2.ppf(p, N) / N
    divergence_patience: int = 300  # consecutive measurements with the window mean above
    #                                      the bound before a re-initialisation
    divergence_check_low: bool = False  # also count a window mean below chi2.ppf(1-p, N)/N
    nis_cap: float = 100.0  # NIS values enter the window capped at this
    # what a NIS window mean (EkfOutput.nis_window_mean) above normal is for this noise model:
    # the thresholds of ekf_node's /diagnostics (diag_warn_nis / diag_error_nis at -1).  With
    # white measurement noise a consistent filter reads about 1; with the correlated model error
    # of a real pack entering R as its white-noise equivalent (voltage_corr_std_v) the NIS is
    # far below 1 (see battery_calibration.py for how those values were chosen)
    nis_window_warn: float = 3.0
    nis_window_error: float = 10.0
    reinit_current_max_a: float = 10.0  # |I| below this: SOC from the inverted model on re-init
    reinit_p_inflation: float = 1.0  # on re-init at high current: P += this * P0
    adaptive_r_window: int = 0  # covariance-matching R from the last N innovations (a design
    #                                      compared in validate_ekf.py; 0 = off)
    # --- clamps / status -----------------------------------------------------------------------
    soc_min: float = 0.0  # SOC state clamp [1]
    soc_max: float = 1.0
    p_eig_floor: float = 1e-14  # eigenvalue floor when P must be repaired
    convergence_soc_std: float = 0.02  # STATUS_CONVERGING while sqrt(P_soc) is above [1]
    no_measurement_timeout_s: float = 2.0  # STATUS_NO_MEASUREMENT after this long without a
    #                                      voltage [s]
    backend: str = 'fast'  # 'fast': float algebra, compiled (.kernel) where numba is there and
    #                        the configuration is one it covers; 'lists': the float algebra
    #                        in Python always (the same numbers); 'filterpy': kf.predict/update
    # --- battery temperature (step(..., temperature_c=)) ------------------------------------
    r_activation_k: float = 0.0  # Arrhenius E_a/R of R0 (and R1, R2 unless rc_activation_k)
    #                                      [K]: exp(E (1/T - 1/T_ref)); 0 = no correction
    rc_activation_k: Optional[float] = None  # Arrhenius of R1 (and R2) [K]; None = r_activation_k
    rc2_activation_k: Optional[float] = None  # Arrhenius of R2 [K]; None = rc_activation_k
    r_temperature_ref_c: float = 25.0  # T_ref of all Arrhenius factors [degC]
    r_temperature_min_c: float = -30.0  # the temperature is clamped to [min, max] [degC]
    r_temperature_max_c: float = 60.0
    ocv_temperature_coeff_v_per_k: float = 0.0  # dOCV/dT of the pack [V/K]: OCV(soc) +
    #                                      coeff * (T - ocv_temperature_ref_c), T clamped as above
    ocv_temperature_ref_c: float = 25.0  # temperature at which the OCV table holds [degC]
    # --- cold start / rest (no soc0, state files) ------------------------------------------------
    cold_start_voltage_std_v: float = 0.2  # extra noise of one at-rest reading [V]
    rest_model_error_std_v: float = 0.0  # sigma of b for a pack at rest (OCV table, hysteresis,
    #                                      entropy; not an overpotential, so not scaled with the
    #                                      temperature): b's prior at a cold start and its level
    #                                      after a long rest [V]; 0 = sigma_b(T)
    cold_start_relax_std_v: float = 0.3  # sigma of v1 and v2 at wake-up (at T_ref, x f_rc) [V]
    cold_start_load_fraction: float = 0.5  # under load their sigma also has this x R f_rc x
    #                                      (|I| - cold_start_rest_current_a), or x |I| with
    #                                      cold_start_load_whole_current
    cold_start_load_whole_current: bool = False  # under load (|I| above the rest current) the
    #                                      unknown polarisation scales with the whole current
    cold_start_rest_current_a: float = 20.0  # currents up to this count as 'at rest' (wake-up
    #                                      loads the at-rest model error already covers) [A]
    cold_start_hysteresis: float = 0.0  # prior mean of h without a state file
    rest_hysteresis_v: float = 0.0  # without an h state: half the split of the at-rest voltage
    #                                      after a charge vs after a discharge, at T_ref [V]; an
    #                                      at-rest reading cannot know which side the pack is on
    #                                      (the history before the rest is unknown): its variance
    #                                      has (H_rest(T) x 1)^2 on top; 0 = none
    rest_hysteresis_activation_k: float = 0.0  # H_rest(T) = H_rest x exp(E (1/T - 1/T_ref)) [K]
    rest_soc_std_per_day: float = 0.003  # SOC sigma added over a rest, per sqrt(day) [1]
    rest_reading_min_s: float = 120.0  # a shorter rest is no at-rest reading: the filter just
    #                                      goes on (the pack has not relaxed; e.g. a restart) [s]
    rest_consistency_nis: float = 25.0  # NIS of the at-rest reading after a rest above which
    #                                      the saved SOC is discarded (charged/used while off)
    unlogged_use_soc_std_per_h: float = 0.03  # SOC sigma per hour of rest when the first
    #                                      sample after it is under load (unlogged use) [1]
    future_tolerance_s: float = 3600.0  # a saved stamp later than the first sample by more
    #                                      than this is refused as future-dated [s]

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not math.isfinite(v):
                raise ValueError(f'EkfConfig.{f.name} must be finite, got {v!r}')
        for name in ('voltage_noise_std_v', 'p0_soc_std', 'p0_vrc_std_v'):
            if not getattr(self, name) > 0:
                raise ValueError(f'EkfConfig.{name} must be > 0')
        for name in (
            'voltage_corr_std_v',
            'rc2_r_ohm',
            'hysteresis_v',
            'model_error_std_v',
            'max_soc_rate_sigma_per_s',
            'max_soc_rate_per_s',
            'model_error_widen_per_k',
            'rest_soc_std_per_day',
            'cold_start_voltage_std_v',
            'rest_model_error_std_v',
            'cold_start_relax_std_v',
            'cold_start_load_fraction',
            'cold_start_rest_current_a',
            'hysteresis_rate_per_ah',
            'q_hysteresis_per_s',
            'future_tolerance_s',
            'unlogged_use_soc_std_per_h',
            'rest_reading_min_s',
            'rest_hysteresis_v',
            'rest_hysteresis_activation_k',
        ):
            if getattr(self, name) < 0:
                raise ValueError(f'EkfConfig.{name} must be >= 0')
        for name in (
            'voltage_corr_time_s',
            'rc2_tau_s',
            'model_error_tau_s',
            'hysteresis_rest_tau_s',
            'p0_hysteresis_std',
            'rest_consistency_nis',
            'nis_window_warn',
            'nis_window_error',
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f'EkfConfig.{name} must be > 0')
        if not -1.0 <= self.cold_start_hysteresis <= 1.0:
            raise ValueError('EkfConfig.cold_start_hysteresis must be in [-1, 1]')
        if not 0.0 < self.gate_probability < 1.0:
            raise ValueError('EkfConfig.gate_probability must be in (0, 1)')
        if self.divergence_window < 2 or self.divergence_patience < 1:
            raise ValueError(
                'EkfConfig.divergence_window must be >= 2 and divergence_patience >= 1'
            )
        if self.adaptive_r_window < 0:
            raise ValueError('EkfConfig.adaptive_r_window must be >= 0')
        if not (math.isfinite(self.p_eig_floor) and self.p_eig_floor >= 0.0):
            raise ValueError('EkfConfig.p_eig_floor must be finite and >= 0')
        if self.backend not in ('fast', 'lists', 'filterpy'):
            raise ValueError("EkfConfig.backend must be 'fast', 'lists' or 'filterpy'")
        if not self.soc_min < self.soc_max:
            raise ValueError('EkfConfig.soc_min must be < soc_max')
        if not self.identified_temperature_min_c <= self.identified_temperature_max_c:
            raise ValueError('EkfConfig.identified_temperature_min_c must be <= _max_c')

    @property
    def gate_threshold(self) -> float:
        return (
            float(self.gate_nis)
            if self.gate_nis is not None
            else _chi2_ppf(self.gate_probability, 1)
        )

    def state_names(self) -> Tuple[str, ...]:
        """Names of the state vector's components, in order (see the module doc)."""
        n = ['soc', 'v1']
        if self.estimate_r0:
            n.append('s')
        if self.estimate_capacity:
            n.append('c')
        if self.rc2_r_ohm > 0:
            n.append('v2')
        if self.hysteresis_v > 0:
            n.append('h')
        if self.model_error_std_v > 0:
            n.append('b')
        return tuple(n)

    def fingerprint(self) -> str:
        """sha256 of every field (canonical JSON): two configs with the same fingerprint run
        the same filter."""
        txt = json.dumps(asdict(self), sort_keys=True, separators=(',', ':'))
        return hashlib.sha256(txt.encode()).hexdigest()
