"""Bad input, time faults and bursts: every node keeps running, rejects or clips by its
documented rule, counts it, reports it on /diagnostics, and never publishes a NaN."""

import math

import pytest

pytest.importorskip('rclpy', reason='rclpy not importable: run the tests through `make test`')
pytestmark = pytest.mark.ros

from rclpy.parameter import Parameter  # noqa: E402
from robutil import battery, drive, powertrain, stamp  # noqa: E402

from bev_energy_model.nodes.diagnostics import ERROR, OK, WARN  # noqa: E402

INF, NAN = math.inf, math.nan


def _model(rig, **params):
    from bev_energy_model.nodes.model_node import ModelNode
    from bev_msgs.msg import DriveSample

    node = rig.add(ModelNode, 'energy_model', **params)
    rig.listen('powertrain_state', 'energy_totals', 'model/battery_state')
    pub = rig.publisher('drive_sample', DriveSample)
    assert rig.connected(pub, 'powertrain_state', 'energy_totals', 'model/battery_state')
    return node, pub


# --- model_node ----------------------------------------------------------------------------------


def test_model_bad_samples_rejected_counted_reported(rig):
    node, pub = _model(rig)
    seq = [drive(0, 0.0, 0.0), drive(1, 1.0, 1.0)]
    bad = [
        drive(2, 2.0, NAN),
        drive(3, 2.0, INF),
        drive(4, 2.0, -INF),
        drive(5, 2.0, 1.0, grade=NAN),
        drive(6, 2.0, -3.0),  # negative speed
        drive(7, 2.0, 51.0),  # 50 m/s^2 over 1 s
        drive(8, 2.0, 1e9),  # absurd speed
        drive(9, 1.0, 1.0),  # duplicate stamp
        drive(10, 0.5, 1.0),
    ]  # slightly earlier stamp
    for m in seq + bad + [drive(11, 2.0, 2.0)]:
        pub.publish(m)
    assert rig.spin(lambda: len(rig.got['powertrain_state']) == 3 and node.received == 12)
    assert [s.sequence for s in rig.got['powertrain_state']] == [0, 1, 11]
    assert node.counters == {
        'non_finite': 4,
        'negative_speed': 1,
        'accel_too_large': 1,
        'speed_too_high': 1,
        'stamp_not_increasing': 2,
    }
    # reported: 9 of 12 rejected -> ERROR, with the counts by reason
    assert rig.spin(
        lambda: (
            'energy_model' in rig.diag
            and rig.last_diag('energy_model')[0] == ERROR
            and rig.last_diag('energy_model')[2]['rejected'] == '9'
        )
    )
    level, message, values = rig.last_diag('energy_model')
    assert level == ERROR and 'rejected' in message
    assert values['rejected'] == '9' and values['rejected.non_finite'] == '4'
    assert values['rejected.accel_too_large'] == '1' and values['received'] == '12'
    # the node keeps working afterwards, and every field it published is finite
    pub.publish(drive(12, 3.0, 3.0))
    assert rig.spin(lambda: len(rig.got['powertrain_state']) == 4)
    rig.assert_no_nan()


def test_model_integrates_over_a_gap(rig):
    """Missing seconds: one step over the gap; at constant speed the totals equal those of the
    complete sequence (distance exactly, energy to the second order of the battery's drift)."""
    from bev_energy_model.core.model import StreamingModel

    node, pub = _model(rig)
    times = [float(t) for t in range(101) if not 30 < t < 60]
    for i, t in enumerate(times):
        pub.publish(drive(i, t, 10.0))
    assert rig.spin(lambda: len(rig.got['energy_totals']) == len(times))
    assert not node.counters
    gap = [s for s in rig.got['powertrain_state'] if s.dt_s > 1.5]
    assert len(gap) == 1 and gap[0].dt_s == pytest.approx(30.0)
    ref = StreamingModel(node.vehicle)
    for t in range(101):
        r = ref.step(float(t), 10.0)
    tot = rig.got['energy_totals'][-1]
    assert tot.distance_m == pytest.approx(1000.0, rel=1e-12)
    assert tot.battery_energy_wh == pytest.approx(r.battery_energy_wh, rel=1e-4)
    assert tot.aux_energy_wh == pytest.approx(r.aux_wh, rel=1e-12)
    assert rig.got['powertrain_state'][-1].soc == pytest.approx(r.soc, abs=1e-6)
    rig.assert_no_nan()


def test_model_burst_of_1000_samples(rig):
    node, pub = _model(rig)
    for i in range(1000):
        pub.publish(drive(i, 0.1 * i, 5.0 + 5.0 * math.sin(0.01 * i)))
    assert rig.spin(lambda: len(rig.got['powertrain_state']) == 1000, 30.0)
    assert not node.counters and [s.sequence for s in rig.got['powertrain_state']] == list(
        range(1000)
    )
    assert rig.spin(
        lambda: any(
            float(v.value) > 0
            for st in rig.diag.get('energy_model', [])
            for v in st.values
            if v.key == 'rate_out_hz'
        ),
        5.0,
    )
    rig.assert_no_nan()


def test_model_sim_time_jump_back_and_samples_before_the_first_clock(rig):
    from rosgraph_msgs.msg import Clock

    from bev_energy_model.nodes.common import clock_qos

    node, pub = _model(rig, use_sim_time=True, soc0=0.8)
    clock = rig.probe.create_publisher(Clock, '/clock', clock_qos())
    assert rig.spin(lambda: clock.get_subscription_count() >= 1)
    # before any /clock: the samples carry their own time; accepted and stamped with it
    for i in range(3):
        pub.publish(drive(i, 500.0 + i, 2.0 * i))
    assert rig.spin(lambda: len(rig.got['powertrain_state']) == 3)
    assert rig.spin(lambda: 'energy_model' in rig.diag)  # diagnostics run without a clock
    for i in range(3, 8):
        clock.publish(Clock(clock=stamp(500.0 + i)))
        pub.publish(drive(i, 500.0 + i, 6.0))
    assert rig.spin(lambda: len(rig.got['powertrain_state']) == 8)
    # sim time restarts at 10 s (a bag looped)
    for i in range(8, 12):
        clock.publish(Clock(clock=stamp(10.0 + i)))
        pub.publish(drive(i, 10.0 + i, 6.0))
    assert rig.spin(lambda: len(rig.got['powertrain_state']) == 12)
    st = rig.got['powertrain_state']
    assert node.resets == 1 and 'time jumped back' in node.last_reset
    assert st[8].dt_s == 0.0 and st[8].soc == 0.8 and st[9].dt_s == pytest.approx(1.0)
    assert not node.counters
    # said so: the clock jump and the reset are on /diagnostics
    assert rig.spin(
        lambda: (
            node.diag.jumps_back >= 1
            and any(
                {v.key: v.value for v in s.values}.get('resets') == '1'
                for s in rig.diag['energy_model']
            )
        ),
        5.0,
    )
    assert any(s.message == 'sim time jumped back' for s in rig.diag['energy_model'])
    rig.assert_no_nan()


# --- pack_sim_node -------------------------------------------------------------------------------


def test_pack_sim_bad_states_and_time_faults(rig):
    from bev_energy_model.nodes.pack_sim_node import PackSimNode
    from bev_msgs.msg import PowertrainState

    node = rig.add(PackSimNode, 'pack_sim', soc0=0.5)
    rig.listen('pack/truth', 'pack/battery_state')
    pub = rig.publisher('powertrain_state', PowertrainState)
    assert rig.connected(pub, 'pack/truth', 'pack/battery_state')
    msgs = [
        powertrain(0, 0.0, 1000.0, 0.0),
        powertrain(1, 1.0, 1000.0),
        powertrain(2, 2.0, NAN),
        powertrain(3, 2.0, INF),
        powertrain(4, 2.0, 1e12),  # beyond physics: limited by the pack
        powertrain(5, 3.0, -1e12),  # regen beyond the charge limit
        powertrain(6, 3.0, 1000.0),  # duplicate stamp
        powertrain(7, 2.5, 1000.0),  # small step back
        powertrain(8, 50.0, 2000.0),  # a gap of 47 s
        powertrain(9, 5.0, 2000.0),  # jumped back 45 s: time base restarts
        powertrain(10, 6.0, 2000.0),
    ]
    for m in msgs:
        pub.publish(m)
    assert rig.spin(lambda: node.received == len(msgs) and len(rig.got['pack/truth']) == 7)
    assert node.counters == {'non_finite': 2, 'stamp_not_increasing': 2}
    assert node.restarts == 1
    tr = rig.got['pack/truth']
    assert [t.sequence for t in tr] == [0, 1, 4, 5, 8, 9, 10]
    veh = node.vehicle
    for t in tr:
        assert (
            -veh.max_charge_current_a - 1e-9 <= t.current_a <= veh.max_discharge_current_a + 1e-9
        )
        assert 0.0 <= t.soc <= 1.0
    assert tr[2].limited and tr[3].limited
    assert rig.spin(
        lambda: 'pack_sim' in rig.diag and rig.last_diag('pack_sim')[0] == WARN
    )  # 4 of 11
    rig.assert_no_nan()


# --- ekf_node ------------------------------------------------------------------------------------


def _ekf(rig, **params):
    from sensor_msgs.msg import BatteryState

    from bev_energy_model.nodes.ekf_node import EkfNode

    node = rig.add(EkfNode, 'soc_ekf', **params)
    rig.listen('soc_estimate', 'ekf/battery_state', 'range_estimate')
    pub = rig.publisher('pack/battery_state', BatteryState)
    assert rig.connected(pub, 'soc_estimate', 'ekf/battery_state')
    return node, pub


def test_ekf_invalid_measurements(rig):
    node, pub = _ekf(rig, soc0=0.6)
    veh = node.vehicle
    v_ok = node.ekf.ocv(0.6)  # at rest: OCV
    msgs = [
        battery(0.0, v_ok, 0.0),
        battery(1.0, v_ok, 0.0),
        battery(2.0, v_ok, NAN),
        battery(2.0, v_ok, INF),  # rejected: no current
        battery(2.0, v_ok, 1e7),  # current beyond physics
        battery(2.0, NAN, 0.0),
        battery(3.0, -INF, 0.0),  # predict only
        battery(4.0, veh.max_voltage_v + 100.0, 0.0),  # outside the pack's range
        battery(5.0, 0.0, 0.0),  # a dead sensor
        battery(5.0, v_ok, 0.0),  # duplicate stamp
        battery(4.5, v_ok, 0.0),  # slightly back
        battery(6.0, v_ok, 0.0),
    ]
    for m in msgs:
        pub.publish(m)
    assert rig.spin(lambda: node.received == len(msgs) and len(rig.got['soc_estimate']) == 7)
    assert node.counters == {
        'measurement_invalid_current': 2,
        'measurement_current_out_of_range': 1,
        'measurement_invalid_voltage': 2,
        'measurement_voltage_out_of_range': 2,
        'stamp_not_increasing': 2,
    }
    est = rig.got['soc_estimate']
    # the out-of-range voltages did not update the filter
    assert [e.measurement_accepted for e in est] == [True, True, False, False, False, False, True]
    assert all(abs(e.soc - 0.6) < 0.01 for e in est)
    assert rig.spin(
        lambda: (
            'soc_ekf' in rig.diag
            and rig.last_diag('soc_ekf')[0] == ERROR
            and rig.last_diag('soc_ekf')[2]['rejected'] == '9'
        )
    )
    _, _, values = rig.last_diag('soc_ekf')
    assert values['rejected.measurement_voltage_out_of_range'] == '2'
    rig.assert_no_nan()


def test_ekf_voltage_margin_is_a_parameter(rig):
    node, pub = _ekf(rig, soc0=0.6, voltage_margin_v=0.0)
    v = node.vehicle.max_voltage_v + 1.0
    pub.publish(battery(0.0, v, 0.0))
    assert rig.spin(lambda: len(rig.got['soc_estimate']) == 1)
    assert node.counters == {'measurement_voltage_out_of_range': 1}
    assert node.set_parameters([Parameter('voltage_margin_v', value=5.0)])[0].successful
    pub.publish(battery(1.0, v, 0.0))
    assert rig.spin(lambda: len(rig.got['soc_estimate']) == 2)
    assert node.counters == {'measurement_voltage_out_of_range': 1}


def test_ekf_integrates_over_a_gap_and_survives_a_burst(rig):
    """A gap of missing seconds (up to max_gap_s) is one prediction over the whole interval:
    with a constant current (voltage unknown: predict only) the SOC equals coulomb counting over
    the time.  (Beyond max_gap_s the time base restarts: tests/robustness/test_time_gaps.py.)"""
    from bev_energy_model.core.ekf import SocEkf

    node, pub = _ekf(rig, soc0=0.9, max_gap_s=3600.0)
    times = [float(t) for t in range(1001) if not 100 < t < 700]  # 10 min missing
    for t in times:
        pub.publish(battery(t, NAN, 50.0))
    assert rig.spin(lambda: len(rig.got['soc_estimate']) == len(times), 30.0)
    cap = node.vehicle.capacity_ah
    assert rig.got['soc_estimate'][-1].soc == pytest.approx(
        0.9 - 50.0 * 1000.0 / 3600.0 / cap, abs=1e-12
    )
    ref = SocEkf(node.vehicle, node.config, soc0=0.9)
    for k in range(1001):
        o = ref.step(1.0 if k else 0.0, 50.0, None)
    # one sample's current over a 10-minute gap is less certain than 600 samples of it
    assert rig.got['soc_estimate'][-1].soc_variance >= o.soc_variance
    assert o.soc == pytest.approx(rig.got['soc_estimate'][-1].soc, abs=1e-12)
    assert rig.got['soc_estimate'][-1].status == 2  # STATUS_NO_MEASUREMENT, said so
    assert rig.spin(lambda: node.diag.level >= WARN)
    rig.assert_no_nan()


def test_ekf_time_jump_back_restarts_the_time_base(rig):
    node, pub = _ekf(rig, soc0=0.7)
    v = node.ekf.ocv(0.7)
    for _k, t in enumerate([100.0, 101.0, 102.0, 3.0, 4.0]):
        pub.publish(battery(t, v, 20.0))
    assert rig.spin(lambda: len(rig.got['soc_estimate']) == 5)
    assert node.time_resets == 1 and not node.counters
    rig.assert_no_nan()


def test_ekf_drive_samples_for_the_range(rig):
    from bev_msgs.msg import DriveSample

    node, _ = _ekf(rig)
    dpub = rig.publisher('drive_sample', DriveSample)
    assert rig.spin(lambda: dpub.get_subscription_count() >= 1)
    for m in [
        drive(0, 0.0, 10.0),
        drive(1, 1.0, NAN),
        drive(2, 1.0, -1.0),
        drive(3, 1.0, 1e6),
        drive(4, 1.0, 10.0),
        drive(5, 1.0, 10.0),
        drive(6, 11.0, 10.0),
    ]:
        dpub.publish(m)
    assert rig.spin(lambda: sum(node.counters.values()) == 4 and node.distance_m > 100.0)
    assert node.counters == {'drive_sample_invalid': 3, 'drive_sample_stamp_not_increasing': 1}
    assert node.distance_m == pytest.approx(110.0)


# --- players and recorder ------------------------------------------------------------------------


def test_cycle_player_under_sim_time_before_any_clock(rig, tmp_path):
    from bev_energy_model.nodes.cycle_player_node import CyclePlayerNode

    csv = tmp_path / 'c.csv'
    csv.write_text('time_s,speed_mps\n0,0\n1,1\n2,2\n3,0\n')
    rig.listen('drive_sample', 'cycle_player/status')
    player = rig.add(
        CyclePlayerNode,
        'cycle_player',
        cycle=str(csv),
        rate_hz=10.0,
        speed_factor=50.0,
        use_sim_time=True,
    )
    assert rig.spin(lambda: player.finished and len(rig.got['drive_sample']) == 31, 10.0)
    assert rig.spin(
        lambda: any(
            rig.last_diag('cycle_player')[2].get('state') == 'finished'
            for _ in [0]
            if 'cycle_player' in rig.diag
        ),
        5.0,
    )
    _, _, values = rig.last_diag('cycle_player')
    assert values['samples_published'] == '31' and values['progress'] == '1'
    rig.assert_no_nan()


def test_recorder_reports_sequence_gaps(rig, tmp_path):
    from bev_energy_model.bag.reader import BagReader
    from bev_energy_model.nodes.recorder_node import RecorderNode
    from bev_msgs.msg import DriveSample

    rec = rig.add(
        RecorderNode,
        'recorder',
        output=str(tmp_path / 'bag'),
        topics='drive_sample:bev_msgs/msg/DriveSample',
    )
    pub = rig.publisher('drive_sample', DriveSample)
    assert rig.spin(lambda: pub.get_subscription_count() >= 1)
    for i in [0, 1, 2, 6, 7, 3]:  # 3 lost, then a restart
        pub.publish(drive(i, float(i), 1.0))
    assert rig.spin(lambda: rec.stats()['messages'] == 6)
    assert rig.spin(lambda: 'recorder' in rig.diag and rig.last_diag('recorder')[0] == WARN, 5.0)
    _, message, values = rig.last_diag('recorder')
    assert 'lost' in message and values['drops'] == '3' and values['sequence_restarts'] == '1'
    rec.close()
    assert BagReader(tmp_path / 'bag').topics['/drive_sample'].count == 6


def test_bag_player_progress_and_bad_content(rig, small_bag):
    """The player republishes bytes (it never decodes them); it reports progress, and the
    model downstream rejects the bad samples the bag holds (NaN speed) by its rule."""
    from bev_energy_model.nodes.bag_player_node import BagPlayerNode
    from bev_energy_model.nodes.model_node import ModelNode

    model = rig.add(ModelNode, 'energy_model')
    rig.listen('powertrain_state', 'bag_player/status')
    player = rig.add(
        BagPlayerNode,
        'bag_player',
        bag=str(small_bag),
        max_speed=True,
        flow_control_source='drive_sample',
        wait_for_subscribers=1,
    )
    assert rig.spin(lambda: player.finished, 10.0)
    assert rig.spin(lambda: model.received == 40, 10.0)
    assert model.counters == {'non_finite': 1}
    assert rig.spin(
        lambda: 'bag_player' in rig.diag and rig.last_diag('bag_player')[2]['state'] == 'finished',
        5.0,
    )
    level, _, values = rig.last_diag('bag_player')
    assert level == OK and values['samples_published'] == '40' and values['progress'] == '1'
    rig.assert_no_nan()


def test_every_node_publishes_diagnostics_at_1_hz(rig):
    from bev_energy_model.nodes.ekf_node import EkfNode
    from bev_energy_model.nodes.model_node import ModelNode
    from bev_energy_model.nodes.pack_sim_node import PackSimNode

    for cls, name in [
        (ModelNode, 'energy_model'),
        (PackSimNode, 'pack_sim'),
        (EkfNode, 'soc_ekf'),
    ]:
        rig.add(cls, name)
    names = ('energy_model', 'pack_sim', 'soc_ekf')
    assert rig.spin(lambda: all(len(rig.diag.get(n, [])) >= 3 for n in names), 15.0), {
        n: len(rig.diag.get(n, [])) for n in names
    }
    for name in names:
        sts = rig.diag[name]
        t = rig.diag_stamps[name]
        gaps = [b - a for a, b in zip(t, t[1:])]
        # 1 Hz by the node's own stamps: the mean period, and no extra reports in between
        assert 0.7 <= (t[-1] - t[0]) / (len(t) - 1) <= 1.4 and min(gaps) > 0.2, (name, gaps)
        assert sts[-1].name == '/' + name and sts[-1].hardware_id == name
        level, message, values = rig.last_diag(name)
        assert level == OK and message == 'ok'
        assert {'rate_in_hz', 'rate_out_hz', 'received', 'published', 'rejected'} <= set(values)
