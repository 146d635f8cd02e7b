"""The recorded pipeline (bev run) and its replay (bev replay): nothing missing from the bag, and
replaying the run's own bag reproduces its estimates message for message."""

import math

import pytest

from bev_energy_model.bag.reader import BagReader, info
from bev_energy_model.nodes.common import stamp_to_s

SCENARIO = {
    'cycle_player': {'cycle': 'us06', 'rate_hz': 2.0, 'start_time_s': 5000.0},
    'pack_sim': {
        'capacity_scale': 0.95,
        'r0_scale': 1.2,
        'voltage_noise_std_v': 0.5,
        'current_bias_a': 0.5,
        'seed': 3,
    },
    'soc_ekf': {'soc0': 0.65, 'range_every_n': 5},
}


def _messages(bag, topic):
    return [m.msg for m in BagReader(bag).messages(topics=[topic], deserialize=True)]


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    import rclpy
    from rclpy.context import Context

    from bev_energy_model.pipeline.builders import build_pipeline

    bag = tmp_path_factory.mktemp('run') / 'demo'
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        pipe = build_pipeline(SCENARIO, context=ctx, record=str(bag))
        assert pipe.run_until_done(timeout_s=120)
        summary = pipe.summary()
        pipe.shutdown()
    finally:
        rclpy.shutdown(context=ctx)
    return bag, summary


def test_recorded_bag_is_complete(recorded):
    bag, s = recorded
    assert s['bag_missing'] == 0 and s['bag_sequence_gaps'] == 0 and s['lost_samples'] == 0
    r = BagReader(bag)
    n = s['samples_published']
    assert n == 1201
    # played at max speed, recorded on the drive's own time (issue 12, item 8): the bag spans
    # the cycle's 600 s from its start stamp, not the few seconds the run took
    assert r.start_ns == pytest.approx(5000e9, abs=1e6)
    assert r.duration_ns == pytest.approx(600e9, abs=1e6)
    assert info(bag)['log_time'][0] == 'header_stamp'
    for topic in (
        '/drive_sample',
        '/powertrain_state',
        '/model/battery_state',
        '/energy_totals',
        '/pack/battery_state',
        '/pack/truth',
        '/soc_estimate',
        '/ekf/battery_state',
    ):
        assert r.topics[topic].count == n, topic
    # the model estimates its calibration (published per 10 s window) but, driving the simulated
    # pack itself, keeps its outputs open loop: no open-loop topic beside them
    assert r.topics['/model_calibration'].count >= 50
    assert '/model/open_loop/battery_state' not in r.topics
    cal = _messages(bag, '/model_calibration')
    assert all(math.isfinite(c.consumption_wh_per_km) and c.consumption_wh_per_km > 0 for c in cal)
    # the pack's 0.5 A current bias is what the calibration sees beyond the preset
    assert 100.0 < cal[-1].aux_steady_w < 300.0
    # one range estimate on the first filter step and every 5th after it
    assert r.topics['/range_estimate'].count == 1 + n // 5
    est = _messages(bag, '/soc_estimate')
    truth = _messages(bag, '/pack/truth')
    assert [stamp_to_s(e.header.stamp) for e in est] == [stamp_to_s(t.header.stamp) for t in truth]
    for e in est:
        assert math.isfinite(e.soc) and e.soc_variance > 0
    # the EKF started 20 points off (prior 0.65 vs truth 0.85) and converged onto the truth pack
    assert abs(est[0].soc - truth[0].soc) > 0.01
    late = [abs(e.soc - t.soc) for e, t in zip(est, truth) if stamp_to_s(e.header.stamp) > 5120.0]
    assert max(late) < 0.02


def test_replay_reproduces_the_estimates(recorded, tmp_path):
    import rclpy
    from rclpy.context import Context

    from bev_energy_model.pipeline.builders import build_replay

    bag, s = recorded
    out = tmp_path / 'replay'
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        # the run's own parameters (bev replay reads them from BAG/summary.json)
        pipe = build_replay(
            str(bag),
            str(out),
            {
                'energy_model': {'calibration': 'estimate', 'measurement_is_step_mean': True},
                'soc_ekf': {'soc0': 0.65, 'range_every_n': 5},
            },
            context=ctx,
        )
        assert pipe.run_until_done(timeout_s=120)
        rs = pipe.summary()
        pipe.shutdown()
    finally:
        rclpy.shutdown(context=ctx)
    assert rs['bag_missing'] == 0
    r = BagReader(out)
    # the replay's bag is on the drive's time as well
    assert (r.start_ns, r.duration_ns) == (BagReader(bag).start_ns, BagReader(bag).duration_ns)
    # inputs beside the new outputs
    for topic in (
        '/drive_sample',
        '/pack/battery_state',
        '/pack/truth',
        '/powertrain_state',
        '/soc_estimate',
        '/range_estimate',
    ):
        assert r.topics[topic].count == BagReader(bag).topics[topic].count, topic
    for topic, fields in [
        (
            '/soc_estimate',
            (
                'soc',
                'soc_variance',
                'rc_voltage_v',
                'innovation_v',
                'nis',
                'r0_ohm',
                'rejected_count',
                'status',
            ),
        ),
        (
            '/range_estimate',
            (
                'range_m',
                'range_lower_m',
                'range_upper_m',
                'remaining_energy_wh',
                'consumption_wh_per_km',
                'window_distance_m',
                'consumption_source',
            ),
        ),
        ('/powertrain_state', ('battery_power_w', 'soc', 'battery_current_a')),
        ('/model_calibration', ('rolling_factor', 'aux_offset_w', 'consumption_wh_per_km')),
    ]:
        a, b = _messages(bag, topic), _messages(out, topic)
        assert len(a) == len(b) > 0
        for x, y in zip(a, b):
            assert x.header.stamp == y.header.stamp
            for f in fields:
                assert getattr(x, f) == getattr(y, f), (topic, f)


def test_replay_applying_the_calibration(recorded, tmp_path):
    """calibration:=apply (the default of bev replay on a bag without recorded parameters): the
    open loop beside the outputs is exactly the run's model; the calibrated chain follows the
    measured pack (closer to it than the open loop once an estimate applies)."""
    import rclpy
    from rclpy.context import Context

    from bev_energy_model.pipeline.builders import build_replay

    bag, _ = recorded
    out = tmp_path / 'replay_apply'
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        pipe = build_replay(
            str(bag),
            str(out),
            {'energy_model': {'measurement_is_step_mean': True}, 'soc_ekf': {'soc0': 0.65}},
            context=ctx,
        )
        assert pipe.run_until_done(timeout_s=120)
        rs = pipe.summary()
        pipe.shutdown()
    finally:
        rclpy.shutdown(context=ctx)
    assert rs['bag_missing'] == 0
    run_states = _messages(bag, '/powertrain_state')
    ol = _messages(out, '/model/open_loop/battery_state')
    cal = _messages(out, '/powertrain_state')
    meas = _messages(bag, '/pack/battery_state')
    assert len(ol) == len(cal) == len(run_states) == len(meas)
    for a, b in zip(run_states, ol):
        assert a.header.stamp == b.header.stamp
        # (BatteryState's fields are float32)
        assert -b.current == pytest.approx(a.battery_current_a, rel=1e-6, abs=1e-4)
        assert b.percentage == pytest.approx(a.soc, rel=1e-6)
    late = [k for k, m in enumerate(meas) if stamp_to_s(m.header.stamp) > 5100.0]
    e_cal = sum(abs(cal[k].battery_current_a + meas[k].current) for k in late)
    e_ol = sum(abs(run_states[k].battery_current_a + meas[k].current) for k in late)
    assert e_cal < e_ol
    assert _messages(out, '/model_calibration')


def test_replay_with_other_settings_changes_the_estimates(recorded, tmp_path):
    import rclpy
    from rclpy.context import Context

    from bev_energy_model.pipeline.builders import build_replay

    bag, _ = recorded
    out = tmp_path / 'replay2'
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        pipe = build_replay(str(bag), str(out), {'soc_ekf': {'soc0': 0.95}}, context=ctx)
        assert pipe.run_until_done(timeout_s=120)
        pipe.shutdown()
    finally:
        rclpy.shutdown(context=ctx)
    a, b = _messages(bag, '/soc_estimate'), _messages(out, '/soc_estimate')
    assert b[0].soc > a[0].soc + 0.01  # the other prior shows in the first estimates
    assert abs(a[-1].soc - b[-1].soc) < 0.02  # both converge on the same pack


def test_replay_bad_input_is_one_clear_error(tmp_path):
    import subprocess

    garbage = tmp_path / 'junk.mcap'
    garbage.write_bytes(b'not a bag at all' * 10)
    proc = subprocess.run(
        ['bev', 'replay', str(garbage), '--out', str(tmp_path / 'o')],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert 'Traceback' not in proc.stderr and proc.stderr.strip().count('\n') == 0, proc.stderr
