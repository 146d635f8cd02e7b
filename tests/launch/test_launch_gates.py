"""The start gates of pipeline.launch.py match what the nodes really subscribe to.

Each stage of the launched chain takes no input before its outputs have as many matched
subscribers as the launch file says (``start_when_matched``), and the player starts once
drive_sample has its count (``wait_for_subscribers``).  A count below the real number of
subscribers lets a stage publish before a consumer listens, and that consumer loses what came
first: pack/battery_state counted 1 (the EKF) while the model, with ``calibration: estimate``,
subscribes too - on a loaded CI machine the pack started on the model's and the recorder's match
and the EKF got none of the 800 measurements.  Here the nodes are built in one process with the
launch file's parameter files and overrides, and every gate is compared with the subscriptions
the chain's nodes create; every data output of a stage must be gated (plus the recorder).
"""

from collections import Counter
import importlib.util
from pathlib import Path

from ament_index_python.packages import get_package_share_directory
import pytest

pytestmark = pytest.mark.ros

SHARE = Path(get_package_share_directory('bev_energy_model'))
NAMES = {'model': 'energy_model', 'pack': 'pack_sim', 'ekf': 'soc_ekf'}


def _launch_module():
    spec = importlib.util.spec_from_file_location(
        'pipeline_launch', SHARE / 'launch' / 'pipeline.launch.py'
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _counts(text: str) -> dict:
    from bev_energy_model.nodes.common import parse_topic_counts

    return {('/' + t.lstrip('/')): n for t, n in parse_topic_counts(text)}


def test_every_gate_counts_the_subscribers_the_nodes_create(ros_context):
    from rclpy.parameter import Parameter

    from bev_energy_model.nodes.cycle_player_node import CyclePlayerNode
    from bev_energy_model.nodes.ekf_node import EkfNode
    from bev_energy_model.nodes.model_node import ModelNode
    from bev_energy_model.nodes.pack_sim_node import PackSimNode
    from bev_energy_model.pipeline import registry

    launch = _launch_module()

    def build(cls, name, exe, **overrides):
        return cls(
            name,
            context=ros_context,
            cli_args=['--ros-args', '--params-file', str(SHARE / 'config' / f'{exe}.yaml')],
            parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()],
        )

    # what pipeline.launch.py sets on top of the parameter files (the drive itself aside)
    model = build(
        ModelNode, 'energy_model', 'model_node',
        calibration='estimate', measurement_is_step_mean=True,
    )  # fmt: skip
    pack = build(PackSimNode, 'pack_sim', 'pack_sim_node')
    ekf = build(EkfNode, 'soc_ekf', 'ekf_node')
    player = build(
        CyclePlayerNode, 'cycle_player', 'cycle_player_node',
        max_speed=True, flow_control_topic='soc_estimate', flow_control_type='soc_estimate',
    )  # fmt: skip
    nodes = {'model': model, 'pack': pack, 'ekf': ekf, 'player': player}
    try:
        subs = Counter(s.topic_name for n in nodes.values() for s in n.subscriptions)
        gates = {'model': launch._MODEL_OUT, 'pack': launch._PACK_OUT, 'ekf': launch._EKF_OUT}
        for stage, (without, with_recorder) in gates.items():
            spec = registry.node(NAMES[stage])
            outputs = {'/' + o.split(':', 1)[0] for o in spec.outputs}
            # the data outputs this node really publishes with these parameters
            published = {p.topic_name for p in nodes[stage].publishers} & outputs
            gate = _counts(with_recorder)
            # every data output is gated, with its chain subscribers + the recorder
            assert set(gate) == published, stage
            assert gate == {t: subs[t] + 1 for t in published}, stage
            # without a recorder: the chain's subscribers, outputs nobody reads left out
            assert _counts(without) == {t: subs[t] for t in published if subs[t]}, stage
        # the player: drive_sample's subscribers in the chain (pipeline.launch.py's
        # wait_for_subscribers: '2', '3' with the recorder)
        assert subs['/drive_sample'] == 2
    finally:
        for n in nodes.values():
            n.destroy_node()
