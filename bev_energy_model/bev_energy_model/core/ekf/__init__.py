"""SOC EKF (no ROS): the filter, its per-battery calibrations and its persistent state.

    from bev_energy_model.core.ekf import (
        SocEkf, run_ekf, EkfConfig, EkfOutput,          # the filter (soc_ekf.py,
                                                        # config.py, output.py, rest.py)
        config_for_vehicle, BATTERY_CALIBRATIONS,               # settings per battery model
        save_state, load_state, StateLoad,              # state files (state_file.py)
        ResumeReport, STATUS_*, EVENT_*, SOC_ESTIMATE_FIELDS)

Node integration (what ekf_node / ``bev run|replay --state-file`` call)::

    cfg = config_for_vehicle(vehicle, **user_overrides)
    ekf = SocEkf(vehicle, cfg, soc0=None)        # None: cold start from the first voltage
    loaded = load_state(path, ekf)               # never raises; loaded.reason for the log
    # at the first measurement (stamp t0, battery temperature T0):
    if loaded.ok:
        report = ekf.resume(loaded.state, t0, T0)    # report.applied / .reason / .rest_s
    out = ekf.step(dt, current_a, voltage_v, temperature_c=T)   # every sample
    # periodically and at shutdown:
    save_state(path, ekf.export_state(stamp_of_the_last_step))
"""

from .battery_calibration import BATTERY_CALIBRATIONS, battery_calibration_of, config_for_vehicle
from .config import EkfConfig, arrhenius
from .output import (
    EVENT_COLD_START,
    EVENT_DIVERGENCE,
    EVENT_NAMES,
    EVENT_NONE,
    EVENT_REST_COLD_START,
    EVENT_REST_READING,
    SOC_ESTIMATE_FIELDS,
    STATUS_CONVERGING,
    STATUS_NO_MEASUREMENT,
    STATUS_OK,
    STATUS_REINITIALISED,
    EkfOutput,
    ResumeReport,
)
from .soc_ekf import SocEkf, run_ekf
from .state_file import (
    STATE_FORMAT,
    STATE_SCHEMA_VERSION,
    StateLoad,
    check_state,
    load_state,
    save_state,
    vehicle_fingerprint,
)

__all__ = [
    'EkfConfig',
    'EkfOutput',
    'SocEkf',
    'ResumeReport',
    'run_ekf',
    'arrhenius',
    'STATUS_OK',
    'STATUS_CONVERGING',
    'STATUS_NO_MEASUREMENT',
    'STATUS_REINITIALISED',
    'EVENT_NONE',
    'EVENT_COLD_START',
    'EVENT_REST_READING',
    'EVENT_REST_COLD_START',
    'EVENT_DIVERGENCE',
    'EVENT_NAMES',
    'SOC_ESTIMATE_FIELDS',
    'BATTERY_CALIBRATIONS',
    'battery_calibration_of',
    'config_for_vehicle',
    'STATE_FORMAT',
    'STATE_SCHEMA_VERSION',
    'StateLoad',
    'save_state',
    'load_state',
    'check_state',
    'vehicle_fingerprint',
]
