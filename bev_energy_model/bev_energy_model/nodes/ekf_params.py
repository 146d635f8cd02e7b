"""ekf_params: the parameters of the soc_ekf node (``ekf_node``), with descriptors and ranges.

A module of its own because the table is long (the filter's noise model, the range estimator,
the input checks, the state file); ``ekf_node`` re-exports it as ``ekf_node.PARAMS``, where the
config generator and the launch checks look.  Defaults of the range come from
``core.range_estimator.RangeConfig`` (one place for each number).

The filter's numbers are "not set" by default (-1, or -273.15 for a temperature): then the
vehicle's EKF calibration supplies them (``core.ekf.config_for_vehicle``: the preset's entry in
``core/ekf/battery_calibration.py``, else ``EkfConfig``'s default, which the description names).
A value given (``-p``, a params file, a replay's recorded parameters) wins.  The two booleans
(``estimate_r0``, ``estimate_capacity``) are always the node's: no calibration sets them (a test
checks).
"""

from __future__ import annotations

from typing import Any, Dict, Optional, Tuple

from bev_energy_model.core.ekf import EkfConfig, config_for_vehicle
from bev_energy_model.core.inputs import DEFAULT_LIMITS
from bev_energy_model.core.range_estimator import RangeConfig
from bev_energy_model.nodes.common import (
    START_PARAMS,
    Param,
    max_gap_param,
    qos_depth_param,
    soc0_param,
    vehicle_param,
)
from bev_energy_model.nodes.diagnostics import DIAG_PARAMS

_D = EkfConfig()
_R = RangeConfig()

#: "not set" (the calibration's value) of the filter's numbers, and of a temperature
NOT_SET = -1.0
NOT_SET_C = -273.15

#: values of ``state_resume`` (see ekf_node's module doc)
STATE_RESUME_MODES = ('continue', 'new_drive')


#: the filter's numbers the calibration may supply: node parameter (= EkfConfig field) -> its
#: "not set" value
CALIBRATED = {}


def _calibrated(
    name: str, description: str, unit: str, lo: float, hi: float, unset=NOT_SET
) -> Param:
    """The EkfConfig field ``name`` as a parameter: ``unset`` (the default) = the
    calibration's."""
    default = getattr(_D, name)
    CALIBRATED[name] = unset

    def check(v: float) -> Optional[str]:
        if v == unset or lo <= v <= hi:
            return None
        return (
            f"{name} must be {unset:g} (the calibration's) or in [{lo:g}, {hi:g}] {unit}".rstrip()
        )

    return Param(
        name,
        unset,
        f"{description}; {unset:g} = the vehicle's EKF calibration (else {default:g})",
        unit,
        lo=min(lo, unset),
        hi=hi,
        validate=check,
        read_only=True,
    )


#: the node's booleans passed to the filter as they are (no calibration sets them)
NODE_CHOICES = ('estimate_r0', 'estimate_capacity')
#: /diagnostics thresholds of the NIS window mean: node parameter -> EkfConfig field
NIS_THRESHOLDS = {'diag_warn_nis': 'nis_window_warn', 'diag_error_nis': 'nis_window_error'}


def filter_config(vehicle, values: Dict[str, Any]) -> Tuple[EkfConfig, Dict[str, Any]]:
    """The EkfConfig the node runs for ``vehicle`` with its parameter ``values``: the vehicle's
    calibration (``config_for_vehicle``) with the numbers that are set, and the node's booleans.
    Returns (config, the values passed over the calibration).  ValueError / TypeError for a
    combination EkfConfig refuses."""
    given = {k: values[k] for k, unset in CALIBRATED.items() if values[k] != unset}
    given.update({k: bool(values[k]) for k in NODE_CHOICES})
    return config_for_vehicle(vehicle, **given), given


def range_config(values: Dict[str, Any]) -> RangeConfig:
    """The RangeConfig the node runs with its parameter ``values``."""
    p = values
    return RangeConfig(
        min_soc=None if p['min_soc'] < 0 else p['min_soc'],
        window_m=p['range_window_m'],
        forgetting_m=p['range_forgetting_m'],
        change_sigma=p['range_change_sigma'],
        reference_cycle=p['reference_cycle'],
        confidence=p['range_confidence'],
        model_rel_std=p['range_model_rel_std'],
    )


def nis_thresholds(config: EkfConfig, values: Dict[str, Any]) -> Tuple[float, float]:
    """(WARN, ERROR) thresholds of the NIS window mean: the parameters, or at -1 the config's."""
    out = []
    for name, field in NIS_THRESHOLDS.items():
        v = values[name]
        out.append(float(getattr(config, field)) if v == NOT_SET else float(v))
    return out[0], out[1]


PARAMS = [
    vehicle_param(
        'vehicle preset or YAML path whose battery (OCV, R0, RC, capacity) the filter uses'
    ),
    soc0_param(
        'SOC estimate (unless a state file was loaded)',
        'cold start: the SOC from the first voltage, read at rest as a BMS reads the pack at '
        "wake-up (before that voltage the preset's soc_initial)",
    ),
    _calibrated(
        'voltage_noise_std_v',
        'voltage sensor noise, 1 sigma',
        'V',
        1e-4,
        50.0,
    ),
    _calibrated(
        'voltage_model_std_v',
        'white model error of the terminal voltage, 1 sigma',
        'V',
        0.0,
        50.0,
    ),
    _calibrated(
        'current_noise_std_a',
        'current sensor white noise, 1 sigma',
        'A',
        0.0,
        100.0,
    ),
    _calibrated(
        'current_bias_std_a',
        'unknown current sensor bias, 1 sigma',
        'A',
        0.0,
        100.0,
    ),
    _calibrated(
        'model_current_std_a',
        'error of the model current used when no measurement arrives, 1 sigma',
        'A',
        0.0,
        500.0,
    ),
    _calibrated('q_soc_per_s', 'SOC random-walk process noise', '1/s', 0.0, 1e-2),
    _calibrated('q_vrc_per_s', 'RC-voltage random-walk process noise', 'V^2/s', 0.0, 10.0),
    _calibrated(
        'p0_soc_std',
        'initial SOC uncertainty with a given soc0, 1 sigma',
        '1',
        1e-4,
        1.0,
    ),
    Param(
        'estimate_r0',
        _D.estimate_r0,
        'augment the state with the R0 scale (follows ageing)',
        read_only=True,
    ),
    Param(
        'estimate_capacity',
        _D.estimate_capacity,
        'augment the state with the capacity',
        read_only=True,
    ),
    _calibrated(
        'r_activation_k',
        'Arrhenius E_a/R of R0 (and the RC branches unless the calibration has their own), '
        'applied with the measured battery temperature (BatteryState.temperature); 0 = no '
        'temperature correction',
        'K',
        0.0,
        20000.0,
    ),
    _calibrated(
        'r_temperature_ref_c',
        'temperature at which the resistance tables hold',
        'degC',
        -40.0,
        80.0,
        unset=NOT_SET_C,
    ),
    _calibrated(
        'gate_probability',
        'innovation gate: chi^2(1) probability (0.999 = NIS 10.83)',
        '1',
        0.5,
        0.999999,
    ),
    Param(
        'state_file',
        '',
        'persistent filter state (JSON; core/ekf/state_file.py): loaded at start (a missing, '
        'corrupt, future-dated or other-vehicle file is a warning and a cold start), resumed at '
        'the first measurement with the rest since it was saved, saved every '
        'state_save_period_s of stamp time, at shutdown and at the end of an in-process run; '
        "'' = none",
        read_only=True,
    ),
    Param(
        'state_save_period_s',
        60.0,
        'save the state file every this much stamp time (atomically: temp file, fsync, '
        'rename); 0 = only at shutdown / the end of an in-process run',
        's',
        lo=0.0,
        hi=1e6,
    ),
    Param(
        'state_resume',
        'continue',
        'how the input relates to the loaded state: continue = it continues the stream the '
        'state was saved from (measurements stamped at or before the saved stamp are already in '
        'it and are dropped: a restart after a crash, a replay restarted from its start); '
        'new_drive = a new drive (bev run / bev replay): the filter goes on from the state at '
        'its first measurement, a start before the saved stamp (logs whose clocks overlap) '
        "counting as no rest.  Either way a state saved more than the calibration's "
        'future_tolerance_s (1 h) after the first measurement is refused as future-dated',
        choices=STATE_RESUME_MODES,
        read_only=True,
    ),
    Param(
        'measurement_timeout_s',
        2.0,
        'without a measurement this long, the model current drives the prediction',
        's',
        lo=0.01,
        hi=3600.0,
    ),
    Param(
        'min_soc',
        _R.min_soc if _R.min_soc is not None else -1.0,
        "SOC treated as empty for the range; -1 = the preset's soc_min",
        '1',
        lo=-1.0,
        hi=1.0,
        read_only=True,
    ),
    Param(
        'range_window_m',
        _R.window_m,
        'distance window of the recent consumption',
        'm',
        lo=100.0,
        hi=1e6,
        read_only=True,
    ),
    Param(
        'range_forgetting_m',
        _R.forgetting_m,
        'exponential forgetting distance of the '
        'long-horizon consumption average; 0 = the recent window only',
        'm',
        lo=0.0,
        hi=1e7,
        read_only=True,
    ),
    Param(
        'range_change_sigma',
        _R.change_sigma,
        'a recent window this many sigma away from the '
        'history average is a change of driving (the history restarts there)',
        '1',
        lo=0.5,
        hi=100.0,
        read_only=True,
    ),
    Param(
        'reference_cycle',
        _R.reference_cycle,
        'shipped cycle whose simulated consumption seeds the range',
        choices=('udds', 'hwfet', 'us06'),
        read_only=True,
    ),
    Param(
        'use_model_calibration',
        True,
        "the range's model consumption from model_calibration (the calibrated model on its "
        "reference drive: model_node's load calibration) while a node publishes it; false = the "
        "preset's on reference_cycle",
        read_only=True,
    ),
    Param(
        'calibration_delay_s',
        20.0,
        'a range estimate uses the latest model_calibration from at least this much stamp '
        'time before it (it waits until the calibration stream has passed that point, so the '
        'result does not depend on which topic arrived first)',
        's',
        lo=0.0,
        hi=3600.0,
        read_only=True,
    ),
    Param(
        'range_model_rel_std',
        _R.model_rel_std,
        "relative 1-sigma error of the calibrated model's reference consumption as a forecast "
        'of the driving ahead, on top of its calibration std (inverse-variance blend with the '
        'history)',
        '1',
        lo=0.0,
        hi=10.0,
        read_only=True,
    ),
    Param(
        'range_confidence',
        _R.confidence,
        'coverage the range bounds aim at',
        '1',
        lo=0.5,
        hi=0.999,
        read_only=True,
    ),
    Param('range_every_n', 10, 'publish range_estimate every N filter steps', lo=1, hi=100000),
    qos_depth_param(),
    Param(
        'voltage_margin_v',
        20.0,
        "a measured voltage farther than this outside the vehicle's "
        '[min_voltage_v, max_voltage_v] is invalid (predict only)',
        'V',
        lo=0.0,
        hi=1000.0,
    ),
    Param(
        'current_margin_a',
        200.0,
        "a measured current farther than this outside the vehicle's "
        'charge / discharge current limits is invalid (sample rejected)',
        'A',
        lo=0.0,
        hi=1e5,
    ),
    Param(
        'max_speed_mps',
        DEFAULT_LIMITS.max_speed_mps,
        'drive samples faster than this are ignored for the distance',
        'm/s',
        lo=1.0,
        hi=200.0,
    ),
    max_gap_param(
        'restarts the time base (of the filter: the estimate is kept; of the distance: the gap '
        'adds none)'
    ),
    Param(
        'diag_warn_nis',
        NOT_SET,
        '/diagnostics WARN when the NIS window mean exceeds this; -1 = what is above normal for '
        "the vehicle's EKF calibration (nis_window_warn: 3 with white noise, where a consistent "
        'filter reads about 1; far lower for a real pack whose correlated model error is in R)',
        '1',
        lo=NOT_SET,
        hi=1000.0,
        validate=lambda v: None if v == NOT_SET or v >= 0 else 'diag_warn_nis must be -1 or >= 0',
    ),
    Param(
        'diag_error_nis',
        NOT_SET,
        "/diagnostics ERROR when the NIS window mean exceeds this; -1 = the calibration's "
        '(nis_window_error: 10 with white noise)',
        '1',
        lo=NOT_SET,
        hi=1000.0,
        validate=lambda v: None if v == NOT_SET or v >= 0 else 'diag_error_nis must be -1 or >= 0',
    ),
] + DIAG_PARAMS
# appended after the shared ones: the process start in separate processes (process.run_node)
PARAMS += START_PARAMS
