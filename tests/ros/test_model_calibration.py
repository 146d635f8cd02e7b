"""model_node's online calibration (calibration apply / estimate / off): the estimate from the
measured pack equals the core's (core.calibration.OnlineCalibration) whatever order the two
topics arrive in; apply runs the chain with it and keeps the open loop beside; estimate publishes
it only; bad measurements are survived; a reset starts the estimator again."""

from dataclasses import replace
import math

import numpy as np
import pytest

from bev_energy_model.nodes.common import s_to_stamp, stamp_to_s

T0 = 3000.0


def _drive(n=1500):
    """UDDS at 10 Hz (its first n samples) and a truth car that differs from the preset."""
    from bev_energy_model.core import load_cycle, load_vehicle, resample, simulate

    veh = load_vehicle('bmw_i3_2014')
    c = resample(load_cycle('udds'), 10.0)
    t, v = c.time_s[:n] + T0, c.speed_mps[:n]
    truth = replace(veh, rolling_resistance=veh.rolling_resistance * 1.3)
    p = simulate(truth, t, v, aux_power_w=np.full(t.size, veh.aux_power_w + 500.0), soc0=0.9)
    return veh, t, v, np.asarray(p.battery_power_w)


def _msgs(k, t, v, p):
    from sensor_msgs.msg import BatteryState

    from bev_msgs.msg import DriveSample

    d = DriveSample(sequence=k, speed_mps=float(v))
    d.header.stamp = s_to_stamp(t)
    m = BatteryState(voltage=360.0, current=-float(p) / 360.0)  # + = charging
    m.header.stamp = d.header.stamp
    return d, m


def _rig(rig, **params):
    from sensor_msgs.msg import BatteryState

    from bev_energy_model.nodes.model_node import ModelNode
    from bev_msgs.msg import DriveSample

    node = rig.add(ModelNode, 'energy_model', soc0=0.9, **params)
    rig.listen('powertrain_state', 'model_calibration', 'model/open_loop/battery_state')
    drive = rig.publisher('drive_sample', DriveSample)
    meas = rig.publisher('pack/battery_state', BatteryState)
    assert rig.spin(
        lambda: (
            drive.get_subscription_count() >= 1
            and (meas.get_subscription_count() >= 1 or params.get('calibration') == 'off')
            and rig.probe.count_publishers('powertrain_state') >= 1
        )
    )
    return node, drive, meas


def _keep_up(rig, node, k, every=200):
    """Let the node take what was published (the queues hold qos_depth messages)."""
    if k % every == every - 1:
        assert rig.spin(lambda: node.received >= k + 1, timeout=30.0)


def _core_windows(veh, t, v, p):
    from bev_energy_model.core import StreamingModel
    from bev_energy_model.core.calibration import OnlineCalibration

    oc = OnlineCalibration(veh, soc0=0.9)
    m = StreamingModel(veh, soc0=0.9)
    wins, rows = [], []
    for k in range(t.size):
        rows.append(m.step(t[k], v[k]))
        wins += oc.add_row(t[k], rows[k])
        wins += oc.add_measurement(
            t[k], float(np.float32(360.0)) * float(np.float32(p[k] / 360.0))
        )
    return wins, rows


def test_apply_the_same_estimate_whatever_the_order_and_the_chain_follows_it(rig):
    veh, t, v, p = _drive()
    node, drive, meas = _rig(rig)
    for k in range(t.size):
        d, m = _msgs(k, t[k], v[k], p[k])
        # the measurement comes first for one half of the samples, last for the other
        first, second = ((meas, m), (drive, d)) if (k // 100) % 2 else ((drive, d), (meas, m))
        first[0].publish(first[1])
        second[0].publish(second[1])
        _keep_up(rig, node, k)
    got = rig.got
    assert rig.spin(
        lambda: len(got['powertrain_state']) == len(got['model/open_loop/battery_state']) == t.size
    )
    wins, rows = _core_windows(veh, t, v, p)
    assert rig.spin(lambda: len(got['model_calibration']) == len(wins) > 10)
    for w, c in zip(wins, got['model_calibration']):
        assert stamp_to_s(c.header.stamp) == pytest.approx(w.time_s, abs=1e-9)
        f = w.calibration.msg_fields(w.consumption_wh_per_km, w.consumption_std_wh_per_km, 'udds')
        for name in ('rolling_factor', 'aero_factor', 'aux_offset_w', 'consumption_wh_per_km'):
            assert getattr(c, name) == f[name], name
    # the open loop beside the outputs is the preset's chain; the outputs follow the pack
    ol = got['model/open_loop/battery_state']
    states = got['powertrain_state']
    assert len(ol) == t.size
    assert all(
        -o.current == pytest.approx(r.battery_current_a, abs=1e-3) for o, r in zip(ol, rows)
    )
    first_applied = wins[0].time_s + 20.0
    late = t > first_applied + 30.0
    assert all(
        s.battery_power_w == r.battery_power_w
        for s, r, k in zip(states, rows, t)
        if k < first_applied
    )
    e_cal = np.array([s.battery_power_w for s in states])[late] - p[late]
    e_ol = np.array([r.battery_power_w for r in rows])[late] - p[late]
    assert abs(np.mean(e_cal)) < 0.3 * abs(np.mean(e_ol))
    assert states[-1].soc < rows[-1].soc  # the pack drew more than the preset says
    rig.assert_no_nan()


def test_estimate_keeps_the_outputs_open_loop(rig):
    veh, t, v, p = _drive(600)
    node, drive, meas = _rig(rig, calibration='estimate')
    for k in range(t.size):
        d, m = _msgs(k, t[k], v[k], p[k])
        drive.publish(d)
        meas.publish(m)
        _keep_up(rig, node, k)
    got = rig.got
    assert rig.spin(lambda: len(got['powertrain_state']) == t.size and node.calibrations >= 5)
    _, rows = _core_windows(veh, t, v, p)
    assert [s.battery_power_w for s in got['powertrain_state']] == [
        r.battery_power_w for r in rows
    ]
    assert not got['model/open_loop/battery_state']
    assert rig.probe.count_publishers('model/open_loop/battery_state') == 0


def test_off_has_no_estimator(rig):
    node, drive, meas = _rig(rig, calibration='off')
    assert node.cal is None
    assert meas.get_subscription_count() == 0
    assert rig.probe.count_publishers('model_calibration') == 0


def test_bad_measurements_are_survived_and_reset_restarts_the_estimator(rig):
    from std_srvs.srv import Trigger

    veh, t, v, p = _drive(400)
    node, drive, meas = _rig(rig)
    for k in range(t.size):
        d, m = _msgs(k, t[k], v[k], p[k])
        if k % 50 == 7:
            m.voltage = math.nan
        if k % 50 == 9:
            m.current = math.inf
        drive.publish(d)
        meas.publish(m)
        if k == 200:  # out of order: an old stamp
            _, old = _msgs(k, t[k] - 0.5, v[k], p[k])
            meas.publish(old)
        _keep_up(rig, node, k)
    got = rig.got
    assert rig.spin(
        lambda: len(got['powertrain_state']) == t.size and node.measurements == t.size + 1
    )
    assert node.cal.out_of_order == 1
    assert node.calibrations >= 3 and 'callback_exception' not in node.counters
    rig.assert_no_nan()
    cli = rig.probe.create_client(Trigger, '/energy_model/reset')
    assert cli.wait_for_service(timeout_sec=5.0)
    fut = cli.call_async(Trigger.Request())
    assert rig.spin(fut.done) and fut.result().success
    assert node.cal.estimator.updates == 0 and node.cal.current is None and node.cal.pending == 0
