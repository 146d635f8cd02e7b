"""Each node on its own: parameters accepted / rejected as documented, sim time, reset, end of
cycle, bad input counted and survived."""

import math

import pytest
from rclpy.parameter import Parameter

from bev_energy_model.nodes.common import (
    StartupError,
    data_qos,
    latched_qos,
    s_to_stamp,
    stamp_to_s,
)


def _sample(i, t, v, grade=0.0, aux=None):
    from bev_msgs.msg import DriveSample

    m = DriveSample(sequence=i, speed_mps=v, grade_rad=grade)
    m.header.stamp = s_to_stamp(t)
    if aux is not None:
        m.has_aux_power, m.aux_power_w = True, aux
    return m


def _model_rig(rig, **params):
    from bev_energy_model.nodes.model_node import ModelNode
    from bev_msgs.msg import DriveSample, EnergyTotals, PowertrainState

    node = rig.add(ModelNode, 'energy_model', **params)
    out = {'states': [], 'totals': []}
    rig.probe.create_subscription(
        PowertrainState, 'powertrain_state', out['states'].append, data_qos()
    )
    rig.probe.create_subscription(EnergyTotals, 'energy_totals', out['totals'].append, data_qos())
    pub = rig.probe.create_publisher(DriveSample, 'drive_sample', data_qos())
    assert rig.spin(
        lambda: (
            pub.get_subscription_count() >= 1
            and rig.probe.count_publishers('powertrain_state') >= 1
        )
    )
    return node, pub, out


# --- model_node ---------------------------------------------------------------------------------


def test_model_parameters_accepted_and_rejected(rig):
    node, _, _ = _model_rig(rig)
    ok = node.set_parameters([Parameter('max_accel_mps2', value=5.0)])[0]
    assert ok.successful and node.params['max_accel_mps2'] == 5.0
    for name, value, why in [
        ('soc0', 2.0, 'range'),
        ('max_accel_mps2', 0.0, 'range'),
        ('soc0', -0.5, 'must be -1 or in [0, 1]'),
        ('vehicle', 'no_such_car', 'no_such_car'),
        ('max_speed_mps', 'fast', 'type'),
        ('qos_depth', 10, 'read-only'),
    ]:
        res = node.set_parameters([Parameter(name, value=value)])[0]
        assert not res.successful, (name, value)
        assert why in res.reason or why == 'read-only', res.reason
    assert node.params['max_accel_mps2'] == 5.0 and node.params['soc0'] == -1.0
    # parameters the node does not own are accepted (use_sim_time is rclpy's)
    assert node.set_parameters([Parameter('use_sim_time', value=False)])[0].successful


def test_model_vehicle_change_reloads_and_resets(rig):
    node, pub, out = _model_rig(rig, soc0=0.6)
    for i in range(3):
        pub.publish(_sample(i, 10.0 + i, 5.0 * i))
    assert rig.spin(lambda: len(out['states']) == 3)
    assert node.set_parameters([Parameter('vehicle', value='bmw_i3_2014_epa')])[0].successful
    assert node.vehicle.name == 'bmw_i3_2014_epa' and node.model.soc == 0.6
    pub.publish(_sample(3, 20.0, 0.0))
    assert rig.spin(lambda: len(out['states']) == 4)
    assert out['states'][3].dt_s == 0.0  # a fresh start after the reload


def test_model_startup_errors_are_clear(ros_context):
    from bev_energy_model.nodes.model_node import ModelNode

    for params, word in [
        ({'soc0': 1.5}, 'soc0'),
        ({'vehicle': 'nope'}, 'nope'),
        ({'max_speed_mps': 'x'}, 'max_speed_mps'),
    ]:
        with pytest.raises(StartupError, match=word):
            ModelNode(
                'bad_model',
                context=ros_context,
                parameter_overrides=[Parameter(k, value=v) for k, v in params.items()],
            )


def test_model_reset_service(rig):
    from std_srvs.srv import Trigger

    node, pub, out = _model_rig(rig, soc0=0.7)
    for i in range(20):
        pub.publish(_sample(i, float(i), min(i, 10) * 1.5))
    assert rig.spin(lambda: len(out['states']) == 20)
    assert out['states'][-1].soc < 0.7
    cli = rig.probe.create_client(Trigger, '/energy_model/reset')
    assert cli.wait_for_service(timeout_sec=5.0)
    fut = cli.call_async(Trigger.Request())
    assert rig.spin(fut.done)
    assert fut.result().success
    pub.publish(_sample(20, 20.0, 15.0))
    assert rig.spin(lambda: len(out['states']) == 21 and len(out['totals']) == 21)
    s = out['states'][-1]
    assert s.dt_s == 0.0 and s.soc == 0.7
    assert out['totals'][-1].battery_energy_wh == 0.0 and out['totals'][-1].distance_m == 0.0


def test_model_rejects_bad_samples_and_keeps_running(rig):
    node, pub, out = _model_rig(rig)
    bad = [
        _sample(1, 1.0, math.nan),
        _sample(2, 1.0, -1.0),
        _sample(3, 1.0, 300.0),
        _sample(4, 1.0, 1.0, grade=math.inf),
        _sample(5, 1.0, 1.0, grade=0.9),
        _sample(6, 1.0, 1.0, aux=-5.0),
        _sample(7, 1.0, 60.0),  # 60 m/s in 1 s: 60 m/s^2
        _sample(8, 0.0, 0.0),  # duplicate stamp
    ]
    pub.publish(_sample(0, 0.0, 0.0))
    for m in bad:
        pub.publish(m)
    pub.publish(_sample(9, 1.0, 1.0))
    assert rig.spin(lambda: len(out['states']) == 2 and sum(node.counters.values()) == 8)
    assert [s.sequence for s in out['states']] == [0, 9]
    assert node.counters == {
        'non_finite': 2,
        'negative_speed': 1,
        'speed_too_high': 1,
        'grade_too_large': 1,
        'negative_aux_power': 1,
        'accel_too_large': 1,
        'stamp_not_increasing': 1,
    }
    for s in out['states']:
        for f in ('battery_power_w', 'soc', 'battery_voltage_v', 'motor_efficiency'):
            assert math.isfinite(getattr(s, f))


def test_model_time_jump_back_resets_cleanly(rig):
    node, pub, out = _model_rig(rig, soc0=0.8)
    for i in range(10):
        pub.publish(_sample(i, 100.0 + i, 10.0))
    pub.publish(_sample(10, 50.0, 10.0))  # sim time restarted (bag looped)
    pub.publish(_sample(11, 51.0, 10.0))
    assert rig.spin(lambda: len(out['states']) == 12)
    assert node.resets == 1
    assert out['states'][10].dt_s == 0.0 and out['states'][10].soc == 0.8
    assert out['states'][11].dt_s == pytest.approx(1.0)


def test_model_notes_of_both_levels_from_one_node(rig):
    """A reset by the service (logged INFO) and then a time jump back (WARN) go through the
    node's one note hook: rclpy refuses a logging call site whose severity changes, which made
    the jump's sample a callback exception (dropped, the reset half done) before."""
    from std_srvs.srv import Trigger

    node, pub, out = _model_rig(rig, soc0=0.7)
    for i in range(5):
        pub.publish(_sample(i, 100.0 + i, 10.0))
    assert rig.spin(lambda: len(out['states']) == 5)
    cli = rig.probe.create_client(Trigger, '/energy_model/reset')
    assert cli.wait_for_service(timeout_sec=5.0)
    fut = cli.call_async(Trigger.Request())
    assert rig.spin(fut.done) and fut.result().success
    pub.publish(_sample(5, 105.0, 10.0))
    pub.publish(_sample(6, 50.0, 10.0))  # sim time restarted: a WARN reset
    assert rig.spin(lambda: len(out['states']) == 7)
    assert 'callback_exception' not in node.counters, node.counters
    assert node.resets == 2 and out['states'][6].dt_s == 0.0 and out['states'][6].soc == 0.7


def test_model_stamps_outputs_with_input_time_under_sim_time(rig):
    from rosgraph_msgs.msg import Clock

    from bev_energy_model.nodes.common import clock_qos

    node, pub, out = _model_rig(rig, use_sim_time=True)
    clock = rig.probe.create_publisher(Clock, '/clock', clock_qos())
    assert rig.spin(lambda: clock.get_subscription_count() >= 1)
    for i in range(5):
        clock.publish(Clock(clock=s_to_stamp(5000.0 + i)))
        pub.publish(_sample(i, 5000.0 + i, float(i)))
    assert rig.spin(lambda: len(out['states']) == 5)
    assert [stamp_to_s(s.header.stamp) for s in out['states']] == [5000.0 + i for i in range(5)]
    assert rig.spin(lambda: abs(node.get_clock().now().nanoseconds * 1e-9 - 5004.0) < 1e-6)


# --- cycle_player_node ---------------------------------------------------------------------------


def test_player_end_of_cycle_repeat_and_clock(rig, tmp_path):
    from rosgraph_msgs.msg import Clock

    from bev_energy_model.nodes.common import clock_qos
    from bev_energy_model.nodes.cycle_player_node import CyclePlayerNode
    from bev_msgs.msg import CycleStatus, DriveSample

    csv = tmp_path / 'ramp.csv'
    csv.write_text('time_s,speed_mps,grade_rad\n0,0,0\n1,2,0.01\n2,4,0.02\n3,4,0\n')
    samples, statuses, clocks = [], [], []
    rig.probe.create_subscription(DriveSample, 'drive_sample', samples.append, data_qos())
    rig.probe.create_subscription(
        CycleStatus, 'cycle_player/status', statuses.append, latched_qos()
    )
    rig.probe.create_subscription(Clock, '/clock', clocks.append, clock_qos())
    player = rig.add(
        CyclePlayerNode,
        'cycle_player',
        cycle=str(csv),
        rate_hz=0.0,
        repeat=3,
        speed_factor=100.0,
        publish_clock=True,
        start_time_s=200.0,
    )
    assert rig.spin(lambda: player.finished and len(samples) == 12, 10.0)
    assert rig.spin(lambda: statuses and statuses[-1].state == CycleStatus.STATE_FINISHED, 5.0)
    st = statuses[-1]
    assert st.samples_total == 12 and st.samples_published == 12 and st.repeats == 3
    assert [m.sequence for m in samples] == list(range(12))
    t = [stamp_to_s(m.header.stamp) for m in samples]
    assert t[:4] == [200.0, 201.0, 202.0, 203.0] and t[4] == pytest.approx(204.0)
    assert all(b > a for a, b in zip(t, t[1:]))  # time continues across repeats
    assert [m.grade_rad for m in samples[:3]] == [0.0, 0.01, 0.02]
    # 8 m per repetition, plus 2 m over each 1 s join from 4 m/s back to the start at 0
    assert st.distance_m == pytest.approx(3 * 8 + 2 * 2, rel=1e-9)
    assert clocks and stamp_to_s(clocks[-1].clock) <= t[-1]


def test_player_real_time_pacing(rig, tmp_path):
    import time

    from bev_energy_model.nodes.cycle_player_node import CyclePlayerNode
    from bev_msgs.msg import DriveSample

    csv = tmp_path / 'c.csv'
    csv.write_text('time_s,speed_mps\n0,0\n1,1\n2,2\n')
    got = []
    rig.probe.create_subscription(
        DriveSample, 'drive_sample', lambda m: got.append(time.monotonic()), data_qos()
    )
    player = rig.add(
        CyclePlayerNode, 'cycle_player', cycle=str(csv), rate_hz=10.0, speed_factor=4.0
    )
    assert rig.spin(lambda: player.finished and len(got) == 21, 10.0)
    # 2 s of cycle at 4x real time: 0.5 s wall
    assert 0.4 < got[-1] - got[0] < 0.8


def test_player_parameters(rig):

    from bev_energy_model.nodes.cycle_player_node import CyclePlayerNode

    with pytest.raises(StartupError, match='rate_hz'):
        CyclePlayerNode(
            'p1',
            context=rig.probe.context,
            parameter_overrides=[Parameter('rate_hz', value=5000.0)],
        )
    with pytest.raises(StartupError, match='no_such_cycle'):
        CyclePlayerNode(
            'p2',
            context=rig.probe.context,
            parameter_overrides=[Parameter('cycle', value='no_such_cycle')],
        )
    player = rig.add(CyclePlayerNode, 'cycle_player', wait_for_subscribers=5)
    assert player.set_parameters([Parameter('speed_factor', value=20.0)])[0].successful
    assert not player.set_parameters([Parameter('speed_factor', value=0.0)])[0].successful
    assert not player.set_parameters([Parameter('cycle', value='hwfet')])[
        0
    ].successful  # read-only
    assert player.published == 0  # still waiting for 5 subscribers


# --- pack_sim_node -------------------------------------------------------------------------------


def test_pack_sim_measures_with_bias_and_resets(rig):
    from sensor_msgs.msg import BatteryState
    from std_srvs.srv import Trigger

    from bev_energy_model.nodes.pack_sim_node import PackSimNode
    from bev_msgs.msg import PackTruth, PowertrainState

    pack = rig.add(PackSimNode, 'pack_sim', soc0=0.9, current_bias_a=2.0, voltage_bias_v=-1.0)
    bss, truths = [], []
    rig.probe.create_subscription(BatteryState, 'pack/battery_state', bss.append, data_qos())
    rig.probe.create_subscription(PackTruth, 'pack/truth', truths.append, data_qos())
    pub = rig.probe.create_publisher(PowertrainState, 'powertrain_state', data_qos())
    assert rig.spin(lambda: pub.get_subscription_count() >= 1)
    for i in range(11):
        s = PowertrainState(sequence=i, battery_power_w=20000.0, dt_s=1.0 if i else 0.0)
        s.header.stamp = s_to_stamp(float(i))
        pub.publish(s)
    assert rig.spin(lambda: len(bss) == 11 and len(truths) == 11)
    tr, bs = truths[-1], bss[-1]
    assert tr.current_a * tr.voltage_v == pytest.approx(20000.0, rel=0.02)
    assert bs.current == pytest.approx(-(tr.current_a + 2.0))  # negative while discharging
    assert bs.voltage == pytest.approx(tr.voltage_v - 1.0)
    assert math.isnan(bs.percentage)  # not measured by the sensors
    assert tr.soc == pytest.approx(
        0.9 - sum(t.current_a for t in truths[1:]) / 3600 / tr.capacity_ah, abs=1e-6
    )
    cli = rig.probe.create_client(Trigger, '/pack_sim/reset')
    assert cli.wait_for_service(timeout_sec=5.0)
    fut = cli.call_async(Trigger.Request())
    assert rig.spin(fut.done) and fut.result().success
    assert pack.pack.soc == 0.9
