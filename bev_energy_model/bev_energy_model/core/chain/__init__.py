"""The estimation chain without ROS: the stage processors the nodes wrap, and the offline chain.

:class:`ModelStage` (model_node's logic: input rules, the streaming model, the online load
calibration and the calibrated chain) and :class:`EkfStage` (ekf_node's: measurement rules, the
stamp ordering of measurements and model-current fallback, the SOC EKF, the measured energy
integral, the distance and the range with its calibration delay) take plain samples with stamps
and return plain outputs; the nodes convert messages to and from them.  :func:`run_chain` feeds
both with a drive's samples in stamp order, as a replay feeds the nodes, and returns what the
nodes would have published (``bev fleet``).  No rclpy, no messages.
"""

from .ekf_stage import CALIBRATION_STALL_S, EkfStage
from .model_stage import CALIBRATION_MODES, ModelStage, SampleOutput
from .offline import ChainResult, ChainSettings, run_chain

__all__ = [
    'CALIBRATION_MODES',
    'CALIBRATION_STALL_S',
    'ChainResult',
    'ChainSettings',
    'EkfStage',
    'ModelStage',
    'SampleOutput',
    'run_chain',
]
