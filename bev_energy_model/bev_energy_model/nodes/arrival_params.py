"""arrival_node's parameters (declared once: the node, its config file and the pipeline's
override check read them from here)."""

from __future__ import annotations

from bev_energy_model.core.forecast import ForecastConfig
from bev_energy_model.nodes.common import (
    Param,
    max_gap_param,
    qos_depth_param,
    time_jump_reset_param,
    vehicle_param,
)
from bev_energy_model.nodes.diagnostics import DIAG_PARAMS
from bev_energy_model.nodes.vehicle_overrides import vehicle_override_params

_F = ForecastConfig()


def _check_min_soc(v: float):
    return None if v == -1.0 or 0.0 <= v < 1.0 else 'min_soc must be -1 or in [0, 1)'


PARAMS = [
    vehicle_param(
        'vehicle preset or YAML path of the energy model the estimate runs (its capacity is '
        "the SOC basis, as the EKF's)"
    ),
    Param(
        'min_soc',
        -1.0,
        "SOC treated as empty for the probability and the margin (a plan's min_arrival_soc "
        "overrides it); -1 = the preset's soc_min",
        '1',
        lo=-1.0,
        hi=0.99,
        validate=lambda v: (
            None if v == -1.0 or 0.0 <= v < 1.0 else 'min_soc must be -1 or in [0, 1)'
        ),
    ),
    Param(
        'publish_period_s',
        1.0,
        'period of arrival_estimate in the time of the input stamps',
        's',
        lo=0.01,
        hi=3600.0,
    ),
    Param(
        'confidence',
        _F.confidence,
        'probability the bounds are meant to cover (two-sided)',
        '1',
        lo=0.5,
        hi=0.999,
        read_only=True,
    ),
    Param(
        'battery_state_topic',
        'pack/battery_state',
        'measured pack (sensor_msgs/BatteryState) whose temperature sets the regen limit; '
        "'' = none",
        read_only=True,
    ),
    Param(
        'bms_soc_topic',
        '',
        "the car's BMS SoC (sensor_msgs/BatteryState percentage, 0..1): where a reading is held "
        'within bms_max_age_s, the SOC on arrival starts from it (carried by the change of '
        "soc_estimate since the reading; core.forecast, SOC basis); '' = from soc_estimate",
        read_only=True,
    ),
    Param(
        'bms_max_age_s',
        _F.bms_max_age_s,
        'a BMS reading older than this (input time) is none: the SOC on arrival starts from '
        'soc_estimate',
        's',
        lo=0.0,
        hi=86400.0,
    ),
    Param(
        'max_speed_mps',
        70.0,
        'drive samples faster than this are ignored for the distance',
        'm/s',
        lo=1.0,
        hi=200.0,
    ),
    *vehicle_override_params("as model_node's: the calibration's factors are relative to it"),
    Param(
        'route_file',
        '',
        'route plan CSV (bev route from-trip) published latched on route_plan at start-up and '
        "used as the plan; '' = wait for a plan on route_plan",
        read_only=True,
    ),
    time_jump_reset_param('restarts the distance driven (and an origin-at-stamp plan with it)'),
    max_gap_param(
        'drive sample restarts the distance integral there (the gap adds no distance; the '
        'distance driven so far is kept)'
    ),
    qos_depth_param(),
] + DIAG_PARAMS
