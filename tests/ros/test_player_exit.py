"""cycle_player_node's exit_at_end (issue 12, item 4: `ros2 launch` never ended): the node ends
once the cycle has been played and its last sample acknowledged, i.e. the chain is done."""

from bev_energy_model.nodes.cycle_player_node import CyclePlayerNode
from bev_energy_model.nodes.model_node import ModelNode


def _csv(tmp_path, n=300):
    p = tmp_path / 'short.csv'
    rows = ['time_s,speed_mps'] + [f'{0.1 * k:.1f},{min(0.05 * k, 10.0):.3f}' for k in range(n)]
    p.write_text('\n'.join(rows) + '\n')
    return p


def test_player_exits_after_the_last_acknowledgement(rig, tmp_path):
    model = rig.add(ModelNode, 'energy_model')
    rig.listen('powertrain_state')
    player = rig.add(
        CyclePlayerNode,
        'cycle_player',
        cycle=str(_csv(tmp_path)),
        rate_hz=0.0,
        max_speed=True,
        exit_at_end=True,
    )
    assert rig.spin(lambda: player.exit_reason is not None, 30.0)
    assert player.finished and player.exit_reason == 'end of cycle'
    # everything went through the model before the player ended
    assert model.received == 300
    assert rig.spin(lambda: len(rig.got['powertrain_state']) == 300)


def test_without_exit_at_end_the_player_stays(rig, tmp_path):
    model = rig.add(ModelNode, 'energy_model')
    player = rig.add(
        CyclePlayerNode, 'cycle_player', cycle=str(_csv(tmp_path, 50)), rate_hz=0.0, max_speed=True
    )
    assert rig.spin(lambda: player.finished, 30.0)
    # the whole cycle went through the model (where an exit_at_end player would have ended)
    assert rig.spin(lambda: model.received == 50, 30.0)
    assert player.exit_reason is None


def test_nothing_acknowledging_ends_at_the_end_of_the_cycle(rig, tmp_path):
    player = rig.add(
        CyclePlayerNode,
        'cycle_player',
        cycle=str(_csv(tmp_path, 50)),
        rate_hz=0.0,
        speed_factor=1000.0,
        wait_for_subscribers=0,
        flow_control_topic='nobody_publishes_this',
        exit_at_end=True,
    )
    assert rig.spin(lambda: player.exit_reason is not None, 30.0)
    assert player.finished
