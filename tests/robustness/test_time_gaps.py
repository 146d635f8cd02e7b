"""A stamp jumping forward is a time-base restart beyond ``max_gap_s`` (issue 18 item 7: a
drive_sample stamp jumping 10^6 s forward drained the model SOC to the floor and added
10,000 km, without a word).  The rule is the same in the model, the pack simulator and the EKF
(``nodes/common.max_gap_param``, default core.inputs.MAX_GAP_S): the gap is not integrated, the
state is kept, the restart is counted and reported like a jump back; a gap up to the limit is
still one step over the whole interval (tests/robustness/test_node_inputs.py)."""

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
import pytest

pytest.importorskip('rclpy', reason='rclpy not importable: run the tests through `make test`')
pytestmark = pytest.mark.ros

from robutil import battery, drive, powertrain, stamp  # noqa: E402

from bev_energy_model.core.inputs import MAX_GAP_S  # noqa: E402


def _model(rig, **params):
    from bev_energy_model.nodes.model_node import ModelNode
    from bev_msgs.msg import DriveSample

    node = rig.add(ModelNode, 'energy_model', **params)
    rig.listen('powertrain_state', 'energy_totals')
    pub = rig.publisher('drive_sample', DriveSample)
    assert rig.connected(pub, 'powertrain_state', 'energy_totals')
    return node, pub


@pytest.mark.parametrize('jump', [1e6, 61.0, 3600.0])
def test_model_forward_jump_is_a_time_base_restart(rig, jump):
    node, pub = _model(rig)
    times = [0.0, 1.0, 2.0, 3.0] + [3.0 + jump + k for k in range(4)]
    for i, t in enumerate(times):
        pub.publish(drive(i, t, 20.0))
    assert rig.spin(lambda: len(rig.got['energy_totals']) == len(times))
    states = rig.got['powertrain_state']
    tot = rig.got['energy_totals'][-1]
    # 6 steps of 1 s at 20 m/s were driven; the gap adds nothing
    assert tot.distance_m == pytest.approx(6 * 20.0, rel=1e-12)
    assert tot.duration_s == pytest.approx(6.0, rel=1e-12)
    assert states[4].dt_s == 0.0  # the sample after the gap is a start row (the pack follows)
    assert states[-1].soc > 0.84 and states[-1].soc == pytest.approx(states[3].soc, abs=1e-3)
    assert node.time_base_restarts == 1 and node.resets == 0 and not node.counters
    assert 'stamp gap' in node.last_time_base_restart
    assert rig.spin(
        lambda: (
            'energy_model' in rig.diag
            and rig.last_diag('energy_model')[2].get('time_base_restarts') == '1'
        )
    )
    rig.assert_no_nan()


def test_model_gap_up_to_the_limit_is_integrated(rig):
    node, pub = _model(rig, max_gap_s=120.0)
    for i, t in enumerate([0.0, 1.0, 101.0, 102.0]):
        pub.publish(drive(i, t, 10.0))
    assert rig.spin(lambda: len(rig.got['energy_totals']) == 4)
    assert rig.got['energy_totals'][-1].distance_m == pytest.approx(1020.0, rel=1e-12)
    assert node.time_base_restarts == 0
    assert MAX_GAP_S < 100.0  # the same gap at the default restarts (the test above)


@settings(
    max_examples=15,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(
    steps=st.lists(
        st.one_of(st.floats(0.05, 2.0), st.floats(61.0, 1e7), st.floats(-1e6, -1.5)),
        min_size=1,
        max_size=15,
    )
)
def test_model_time_sequences(rig, steps):
    """Any mix of normal steps, forward gaps and jumps back: the model's distance is exactly the
    integral over the steps it integrated (never over a gap), every jump is counted."""
    from bev_energy_model.nodes.model_node import ModelNode
    from bev_msgs.msg import DriveSample

    node = rig.add(ModelNode, f'energy_model_{id(steps)}')
    pub = rig._pubs.get('drive_sample') or rig.publisher('drive_sample', DriveSample)
    assert rig.spin(lambda: pub.get_subscription_count() >= 1)
    ts = [1e9]
    for dt in steps:
        ts.append(ts[-1] + dt)
    for i, x in enumerate(ts):
        pub.publish(drive(i, x, 5.0))
    assert rig.spin(lambda: node.received == len(ts))
    pairs = list(zip(ts, ts[1:]))
    assert node.time_base_restarts == sum(1 for a, b in pairs if b - a > MAX_GAP_S)
    assert node.resets == sum(1 for a, b in pairs if a - b > 1.0) and not node.counters
    integrated = sum(b - a for a, b in pairs if 0 < b - a <= MAX_GAP_S)
    segs = node.segments + [node.segment_totals()]
    assert sum(s['distance_m'] for s in segs) == pytest.approx(5.0 * integrated, rel=1e-6)
    rig.ex.remove_node(node)
    rig.nodes.remove(node)
    node.destroy_node()


def test_pack_sim_forward_jump_keeps_the_truth(rig):
    from bev_energy_model.nodes.pack_sim_node import PackSimNode
    from bev_msgs.msg import PowertrainState

    node = rig.add(PackSimNode, 'pack_sim')
    rig.listen('pack/truth', 'pack/battery_state')
    pub = rig.publisher('powertrain_state', PowertrainState)
    assert rig.connected(pub, 'pack/truth')
    times = [0.0, 1.0, 2.0, 2.0 + 1e6, 3.0 + 1e6]
    for i, t in enumerate(times):
        pub.publish(powertrain(i, t, 50000.0, dt_s=0.0 if i == 0 else 1.0))
    assert rig.spin(lambda: len(rig.got['pack/truth']) == len(times))
    soc = [m.soc for m in rig.got['pack/truth']]
    per_s = soc[1] - soc[2]
    assert per_s > 0 and soc[3] == pytest.approx(soc[2], abs=1e-12)  # the gap drew nothing
    assert soc[4] == pytest.approx(soc[3] - per_s, rel=1e-3)
    assert node.restarts == 1 and not node.counters
    rig.assert_no_nan()


def test_ekf_forward_jump_keeps_the_estimate_and_adds_no_distance(rig):
    from sensor_msgs.msg import BatteryState

    from bev_energy_model.nodes.ekf_node import EkfNode
    from bev_msgs.msg import DriveSample

    node = rig.add(EkfNode, 'soc_ekf', soc0=0.8, range_every_n=1)
    rig.listen('soc_estimate', 'range_estimate')
    mpub = rig.publisher('pack/battery_state', BatteryState)
    dpub = rig.publisher('drive_sample', DriveSample)
    assert rig.connected(mpub, 'soc_estimate') and rig.spin(
        lambda: dpub.get_subscription_count() >= 1
    )
    times = [0.0, 1.0, 2.0, 2.0 + 1e6, 3.0 + 1e6, 4.0 + 1e6]
    for i, t in enumerate(times):
        dpub.publish(drive(i, t, 20.0))
    assert rig.spin(lambda: node.distance_restarts == 1 and node.stage._drive_t == times[-1])
    for t in times:  # voltage unknown: the prediction alone, coulomb counting
        mpub.publish(battery(t, math.nan, 100.0))
    assert rig.spin(lambda: len(rig.got['soc_estimate']) == len(times))
    est = rig.got['soc_estimate']
    # 100 A over the 4 integrated seconds, not over 10^6 s (which would empty the pack)
    cap = node.vehicle.capacity_ah
    assert est[-1].soc == pytest.approx(0.8 - 100.0 * 4.0 / 3600.0 / cap, abs=1e-9)
    assert node.time_resets == 1 and node.distance_restarts == 1
    assert node.distance_m == pytest.approx(4 * 20.0, rel=1e-12)
    assert set(node.counters) == {'measurement_invalid_voltage'}
    rig.assert_no_nan()
    assert math.isfinite(rig.got['range_estimate'][-1].range_m)


def test_ekf_forward_jump_on_the_model_current(rig):
    """Without measurements the model current drives the filter (core/input_order.py); a
    forward stamp gap in that stream is a time-base restart too (ekf_node._run checks every
    step the ordering returns, whichever input it takes)."""
    from bev_energy_model.nodes.ekf_node import EkfNode
    from bev_msgs.msg import PowertrainState

    node = rig.add(EkfNode, 'soc_ekf', soc0=0.8, measurement_timeout_s=0.05)
    rig.listen('soc_estimate')
    pub = rig.publisher('powertrain_state', PowertrainState)
    assert rig.connected(pub, 'soc_estimate') or rig.spin(
        lambda: pub.get_subscription_count() >= 1
    )
    times = [0.0, 1.0, 2.0, 3.0, 3.0 + 1e6, 4.0 + 1e6, 5.0 + 1e6]
    for i, t in enumerate(times):
        m = PowertrainState(sequence=i, battery_current_a=100.0, dt_s=1.0)
        m.header.stamp = stamp(t)
        pub.publish(m)
    # the first sample is the base of the timeout: every later one is stepped
    assert rig.spin(lambda: len(rig.got['soc_estimate']) == len(times) - 1)
    est = rig.got['soc_estimate']
    cap = node.vehicle.capacity_ah
    # 100 A over the 4 integrated seconds (1-3 and the two after the gap), not over 10^6 s
    assert est[-1].soc == pytest.approx(0.8 - 100.0 * 4.0 / 3600.0 / cap, abs=1e-9)
    assert node.time_resets == 1
    rig.assert_no_nan()


def test_three_nodes_declare_the_same_rule():
    from bev_energy_model.nodes import ekf_params, model_node, pack_sim_node

    for params in (model_node.PARAMS, pack_sim_node.PARAMS, ekf_params.PARAMS):
        (p,) = [p for p in params if p.name == 'max_gap_s']
        assert p.default == MAX_GAP_S and p.unit == 's'
