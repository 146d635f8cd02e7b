"""ekf_node's range with the model's calibration (model_calibration): the calibrated model's
consumption is blended in, from the latest calibration at least calibration_delay_s before each
estimate, whatever order the topics arrive in; without a publisher of it nothing waits."""

from bev_energy_model.nodes.common import data_qos, s_to_stamp

T0 = 7000.0
N = 1200  # 120 s at 10 Hz


def _inputs(consumption=150.0, cycle='hwfet'):
    from sensor_msgs.msg import BatteryState

    from bev_msgs.msg import DriveSample, ModelCalibration

    out = []
    for k in range(N):
        st = s_to_stamp(T0 + 0.1 * k)
        d = DriveSample(sequence=k, speed_mps=10.0)
        d.header.stamp = st
        m = BatteryState(voltage=370.0, current=-20.0, temperature=20.0)
        m.header.stamp = st
        out.append(('drive', d))
        out.append(('meas', m))
        if k % 100 == 99:
            c = ModelCalibration(consumption_wh_per_km=consumption, consumption_std_wh_per_km=2.0)
            c.reference_cycle = cycle
            c.header.stamp = st
            out.append(('cal', c))
    return out


def _run(rig, order, name='soc_ekf'):
    from sensor_msgs.msg import BatteryState

    from bev_energy_model.nodes.ekf_node import EkfNode
    from bev_msgs.msg import DriveSample, ModelCalibration, RangeEstimate

    node = rig.add(EkfNode, name, soc0=0.8, range_every_n=10)
    got = []
    sub = rig.probe.create_subscription(RangeEstimate, 'range_estimate', got.append, data_qos())
    pubs = {
        'drive': rig.publisher('drive_sample', DriveSample),
        'meas': rig.publisher('pack/battery_state', BatteryState),
        'cal': rig.publisher('model_calibration', ModelCalibration),
    }
    assert rig.spin(lambda: all(p.get_subscription_count() >= 1 for p in pubs.values()))
    for i, (kind, msg) in enumerate(order):
        pubs[kind].publish(msg)
        if i % 300 == 299:
            sent = sum(1 for k, _ in order[: i + 1] if k == 'meas')
            assert rig.spin(lambda sent=sent: node.received >= sent)
    assert rig.spin(lambda: node.received == N)
    assert rig.spin(lambda: len(got) == node.ranges_published)
    node.flush_ranges_final()
    assert rig.spin(lambda: len(got) == node.ranges_published == 1 + N // 10)
    rig.probe.destroy_subscription(sub)
    rig.ex.remove_node(node)
    rig.nodes.remove(node)
    node.destroy_node()
    return got


FIELDS = ('range_m', 'range_lower_m', 'consumption_wh_per_km', 'consumption_source')


def test_range_uses_the_calibration_whatever_the_order(rig):
    base = _inputs()
    # calibrations late: each one 4 s (40 samples) after its stamp
    late = [x for x in base if x[0] != 'cal']
    for kind, msg in base:
        if kind == 'cal':
            k = round((msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9 - T0) / 0.1)
            pos = min(len(late), 2 * (k + 40))
            late.insert(pos, (kind, msg))
    a = _run(rig, base)
    b = _run(rig, late)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x.header.stamp == y.header.stamp
        for f in FIELDS:
            assert getattr(x, f) == getattr(y, f), f
    # before the first calibration applies (its stamp + 20 s) the preset's reference cycle; then
    # the calibration's (and its consumption pulls the blend)
    cyc = [(x.header.stamp.sec + x.header.stamp.nanosec * 1e-9 - T0, x.reference_cycle) for x in a]
    assert all(c == 'udds' for t, c in cyc if t < 9.9 + 20.0 - 1e-6)
    assert all(c == 'hwfet' for t, c in cyc if t > 9.9 + 20.0 + 1e-6)
    c = _run(rig, _inputs(consumption=300.0))
    assert c[-1].consumption_wh_per_km > a[-1].consumption_wh_per_km + 5.0


def test_without_a_publisher_nothing_waits(rig):
    from sensor_msgs.msg import BatteryState

    from bev_energy_model.nodes.ekf_node import EkfNode
    from bev_msgs.msg import DriveSample, RangeEstimate

    node = rig.add(EkfNode, 'soc_ekf', soc0=0.8, range_every_n=10)
    got = []
    rig.probe.create_subscription(RangeEstimate, 'range_estimate', got.append, data_qos())
    drive = rig.publisher('drive_sample', DriveSample)
    meas = rig.publisher('pack/battery_state', BatteryState)
    assert rig.spin(lambda: drive.get_subscription_count() and meas.get_subscription_count())
    n = 0
    for kind, msg in _inputs()[:600]:
        if kind == 'drive':
            drive.publish(msg)
        elif kind == 'meas':
            meas.publish(msg)
            n += 1
    assert rig.spin(lambda: node.received == n and len(got) == 1 + n // 10)
    assert node.range_pending == 0
    assert all(x.reference_cycle == 'udds' for x in got)
