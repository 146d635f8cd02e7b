"""The node table (pipeline/registry.py) agrees with the nodes it names: each class exists and
declares its PARAMS, each listed output is a topic the node really publishes with that type, the
status topics are latched; and the data QoS the nodes use is the one bags store by default."""

import pytest

from bev_energy_model.pipeline import registry


@pytest.mark.parametrize('spec', registry.NODES, ids=lambda s: s.name)
def test_registry_entry_matches_the_node(ros_context, spec, tmp_path):
    from rclpy.parameter import Parameter

    extra = {
        'recorder': [Parameter('output', value=str(tmp_path / 'bag'))],
        'bag_player': [Parameter('bag', value=str(_small_bag(tmp_path)))],
        # with a plan file it publishes the plan (latched) beside its estimates
        'arrival': [Parameter('route_file', value=str(_small_route(tmp_path)))],
    }.get(spec.name, [])
    node = registry.node_class(spec.name)(
        spec.name, context=ros_context, parameter_overrides=extra
    )
    try:
        assert {p.name for p in registry.params(spec.name)} <= {n for n in node.params.values}
        published = dict(node.get_publisher_names_and_types_by_node(spec.name, '/'))
        for item in spec.outputs + ((spec.status,) if spec.status else ()):
            topic, typ = item.split(':')
            assert published.get('/' + topic) == [typ], (spec.name, topic, published)
    finally:
        node.destroy_node()


def _small_bag(tmp_path):
    from bev_energy_model.bag.writer import BagWriter
    from bev_msgs.msg import DriveSample

    path = tmp_path / 'in_bag'
    with BagWriter(path) as w:
        w.write_msg('/drive_sample', DriveSample(), 1_000_000_000)
    return path


def _small_route(tmp_path):
    path = tmp_path / 'route.csv'
    path.write_text('length_m,grade_rad,speed_mps,stops\n1000,0,10,0\n')
    return path


def test_derived_lists():
    assert registry.RUN_NODES == (
        'cycle_player',
        'energy_model',
        'pack_sim',
        'soc_ekf',
        'arrival',  # only with --route
        'recorder',
    )
    assert registry.REPLAY_NODES == (
        'bag_player',
        'energy_model',
        'soc_ekf',
        'arrival',
        'recorder',
    )
    assert registry.option_nodes(('route',)) == ('arrival',) and registry.option_nodes() == ()
    assert registry.REPLAYED_STAGES == ('energy_model', 'soc_ekf')
    # with --route the recorded plan and estimates are replaced, without they are played
    assert not {'/route_plan', '/arrival_estimate'} & set(registry.REPLAY_OUTPUTS)
    assert {'/route_plan', '/arrival_estimate'} <= set(registry.replay_outputs(('route',)))
    # a replay never plays what it computes itself, and plays the measured pack
    assert '/pack/battery_state' not in registry.REPLAY_OUTPUTS
    assert {'/powertrain_state', '/soc_estimate', '/bag_player/status', '/clock'} <= set(
        registry.REPLAY_OUTPUTS
    )
    assert len(set(registry.RECORDED)) == len(registry.RECORDED) == 12
    assert registry.model_outputs('apply') == registry.node('energy_model').outputs
    assert len(registry.model_outputs('estimate')) == 4 and len(registry.model_outputs('off')) == 3


def test_data_qos_is_the_bags_default_profile(tmp_path):
    from bev_energy_model.bag import qos
    from bev_energy_model.bag.reader import BagReader
    from bev_energy_model.bag.writer import BagWriter
    from bev_energy_model.nodes.common import data_qos
    from bev_msgs.msg import DriveSample

    assert qos.profile_to_dict(data_qos()) == qos.data_profile()
    assert qos.profile_to_dict(data_qos(7)) == qos.data_profile(7)
    with BagWriter(tmp_path / 'b') as w:
        w.write_msg('/drive_sample', DriveSample(), 1)
    assert BagReader(tmp_path / 'b').topics['/drive_sample'].qos_profiles == [qos.data_profile()]
