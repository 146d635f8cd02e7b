"""What one SOC EKF step reports: status and event codes, the SocEstimate field list,
:class:`EkfOutput` and :class:`ResumeReport` (no ROS; the filter is in :mod:`.soc_ekf`)."""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Dict

# bev_msgs/SocEstimate status constants
STATUS_OK = 0
STATUS_CONVERGING = 1
STATUS_NO_MEASUREMENT = 2
STATUS_REINITIALISED = 3

# EkfOutput.event: why a step re-initialised (STATUS_REINITIALISED) or read the pack at rest
EVENT_NONE = 0
EVENT_COLD_START = 1  #: SOC from the at-rest reading of the first voltage (no prior)
EVENT_REST_READING = 2  #: first voltage after a resumed state: at-rest reading on the prior
EVENT_REST_COLD_START = 3  #: ... inconsistent with the carried SOC: SOC from the voltage
EVENT_DIVERGENCE = 4  #: NIS window above its bound for divergence_patience measurements
EVENT_NAMES = {
    EVENT_NONE: '',
    EVENT_COLD_START: 'cold start from the at-rest voltage',
    EVENT_REST_READING: 'at-rest reading after the rest',
    EVENT_REST_COLD_START: 'at-rest voltage inconsistent with the saved SOC: cold start',
    EVENT_DIVERGENCE: 'divergence re-initialisation',
}

#: fields of bev_msgs/msg/SocEstimate.msg (besides the header), in message order
SOC_ESTIMATE_FIELDS = (
    'soc',
    'soc_variance',
    'rc_voltage_v',
    'rc_voltage_variance_v2',
    'capacity_estimated',
    'capacity_ah',
    'capacity_variance_ah2',
    'resistance_estimated',
    'r0_ohm',
    'r0_variance_ohm2',
    'current_a',
    'current_measured',
    'innovation_v',
    'innovation_variance_v2',
    'normalized_innovation',
    'nis',
    'measurement_accepted',
    'update_count',
    'rejected_count',
    'reinit_count',
    'status',
)


@dataclass
class EkfOutput:
    """One step's estimate.  The first 21 fields are bev_msgs/SocEstimate's (same names/units)."""

    soc: float
    soc_variance: float
    rc_voltage_v: float
    rc_voltage_variance_v2: float
    capacity_estimated: bool
    capacity_ah: float
    capacity_variance_ah2: float
    resistance_estimated: bool
    r0_ohm: float
    r0_variance_ohm2: float
    current_a: float
    current_measured: bool
    innovation_v: float
    innovation_variance_v2: float
    normalized_innovation: float
    nis: float
    measurement_accepted: bool
    update_count: int
    rejected_count: int
    reinit_count: int
    status: int
    # extras (not in the message)
    r0_scale: float = 1.0
    invalid_count: int = 0  # steps/inputs dropped for being non-finite or dt < 0
    nis_window_mean: float = 0.0
    event: int = EVENT_NONE  # EVENT_* of this step (the reason for STATUS_REINITIALISED)
    rc2_voltage_v: float = 0.0  # v2 (0 without the second RC branch) [V]
    hysteresis_voltage_v: float = 0.0  # H(T) * h [V]
    model_error_std_v: float = 0.0  # sqrt(P_bb): the slow model error's present sigma [V]
    update_weight: float = 1.0  # R / R_inflated of this update (< 1: evidence-bounded)

    @property
    def soc_var(self) -> float:
        return self.soc_variance

    def msg_fields(self) -> Dict[str, object]:
        """Exactly the SocEstimate fields (python types), for a ROS node to copy."""
        return {k: getattr(self, k) for k in SOC_ESTIMATE_FIELDS}


@dataclass
class ResumeReport:
    """What :meth:`SocEkf.resume` did with a saved state."""

    applied: bool  # False: refused (reason), the filter cold-starts
    reason: str  # human-readable summary (always set)
    rest_s: float = 0.0  # rest applied [s] (0 when the raw rest was negative)
    raw_rest_s: float = 0.0  # first stamp - saved stamp [s] (may be negative)
    negative_rest: bool = False  # the raw rest was negative (overlapping logs): counted as 0


def _finite(x) -> bool:
    try:
        return math.isfinite(x)
    except TypeError:
        return False
