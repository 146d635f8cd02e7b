"""`bev run` / `bev replay` end with the truth about their samples (issue 18 items 5, 12 and the
DDS cross-talk found in the same session; pipeline/runner.py):

* counts that add up by construction: published = modelled + rejected + failed + lost, lost never
  negative (a healthy replay said -7, two Ctrl-C "0 published, -1481 lost"), rejected samples
  reported as rejected (not as "lost (sequence gaps)");
* a mid-run ``~/reset`` or vehicle change is reported with the distance since it and the run's
  total (UDDS was printed as 6.81 km without a word);
* a stall (a window of samples every stage refuses, flow control that never acknowledges, a
  source that never starts) ends the run in seconds with an error naming the stage, not at
  ``--timeout-s``;
* the cycle is checked against the model's effective limits before the run (a cycle the model
  rejects would otherwise stall it);
* another pipeline on the same ROS_DOMAIN_ID is refused at the start and stops a running one.
"""

import json
import math
import signal
import subprocess
import time

import pytest
from rosutil import spin_until

from bev_energy_model.errors import StartupError

SHORT = {'start_time_s': 1000.0}


@pytest.fixture
def short_cycle(tmp_path):
    """60 s, up to 12 m/s, a little uphill: 601 samples at 10 Hz."""
    path = tmp_path / 'short.csv'
    rows = ['time_s,speed_mps,grade_rad'] + [
        f'{t},{min(t, 60 - t, 15) * 0.8:.3f},0.02' for t in range(61)
    ]
    path.write_text('\n'.join(rows) + '\n')
    return path


def _identity(s):
    assert s['samples_published'] == (
        s['powertrain_states'] + s['rejected_by_model'] + s['samples_failed'] + s['lost_samples']
    ), s
    assert s['samples_received'] == s['samples_published'] - s['lost_samples']
    for k in ('samples_published', 'powertrain_states', 'rejected_by_model', 'lost_samples'):
        assert s[k] >= 0, (k, s[k])
    assert sum(s['samples_rejected_by_reason'].values()) == s['rejected_by_model']


def _run(ctx, overrides, record=None, **kw):
    from bev_energy_model.pipeline.builders import build_pipeline

    pipe = build_pipeline(overrides, context=ctx, record=record)
    try:
        ok = pipe.run_until_done(**kw)
        return ok, pipe.summary(), pipe
    finally:
        pipe.shutdown()


def test_healthy_run_counts_add_up(ros_context, short_cycle):
    ok, s, _ = _run(ros_context, {'cycle_player': {'cycle': str(short_cycle), **SHORT}})
    assert ok and 'error' not in s
    _identity(s)
    assert s['samples_published'] == 601 and s['lost_samples'] == 0 == s['rejected_by_model']
    assert s['model_resets'] == 0 and 'segments' not in s


def test_replay_counts_and_rejected_samples(ros_context, tmp_path, short_cycle):
    """A replay of a run's bag: lost 0 (was -7: measurements were counted as drive samples);
    a bag with bad drive samples: they show as rejected, not as lost or as sequence gaps."""
    from rclpy.serialization import serialize_message

    from bev_energy_model.bag.writer import BagWriter
    from bev_energy_model.commands.run import format_summary
    from bev_energy_model.nodes.common import s_to_stamp
    from bev_energy_model.pipeline.builders import build_replay
    from bev_msgs.msg import DriveSample

    bag = tmp_path / 'run'
    ok, _, _ = _run(
        ros_context, {'cycle_player': {'cycle': str(short_cycle), **SHORT}}, record=str(bag)
    )
    assert ok
    pipe = build_replay(str(bag), str(tmp_path / 'r'), context=ros_context)
    try:
        assert pipe.run_until_done(timeout_s=120)
        s = pipe.summary()
    finally:
        pipe.shutdown()
    _identity(s)
    assert s['samples_published'] == 601 and s['lost_samples'] == 0
    # a bag of 200 drive samples, 30 of them NaN in the middle, and no measurements
    bad = tmp_path / 'bad'
    w = BagWriter(bad)
    w.add_topic('/drive_sample', 'bev_msgs/msg/DriveSample')
    for i in range(200):
        m = DriveSample(sequence=i, speed_mps=math.nan if 80 <= i < 110 else 5.0)
        m.header.stamp = s_to_stamp(2000.0 + 0.1 * i)
        w.write('/drive_sample', serialize_message(m), int(round((2000.0 + 0.1 * i) * 1e9)))
    w.close()
    pipe = build_replay(str(bad), str(tmp_path / 'r2'), context=ros_context)
    try:
        assert pipe.run_until_done(timeout_s=120)
        s = pipe.summary()
    finally:
        pipe.shutdown()
    _identity(s)
    assert s['rejected_by_model'] == 30 and s['samples_rejected_by_reason'] == {'non_finite': 30}
    assert s['lost_samples'] == 0 and s['bag_sequence_gaps'] == 0
    text = format_summary(s)
    assert '30 rejected (non_finite: 30)' in text and '0 lost in transport' in text, text


@pytest.mark.parametrize('how', ['reset service', 'vehicle'])
def test_mid_run_reset_is_reported(ros_context, short_cycle, how):
    from rclpy.parameter import Parameter
    from std_srvs.srv import Trigger

    from bev_energy_model.commands.run import format_summary
    from bev_energy_model.core import load_cycle, load_vehicle, resample, simulate
    from bev_energy_model.nodes.common import data_qos
    from bev_energy_model.pipeline.builders import build_pipeline
    from bev_msgs.msg import PowertrainState

    pipe = build_pipeline(
        {'cycle_player': {'cycle': str(short_cycle), **SHORT}}, context=ros_context
    )
    try:
        model = pipe.nodes['energy_model']
        client = pipe.monitor.create_client(Trigger, '/energy_model/reset')
        seen = []

        def on_state(msg):
            seen.append(msg)
            if len(seen) == 300:
                if how == 'vehicle':
                    model.set_parameters([Parameter('vehicle', value='bmw_i3_2014_epa')])
                else:
                    client.call_async(Trigger.Request())

        pipe.monitor.create_subscription(PowertrainState, 'powertrain_state', on_state, data_qos())
        assert pipe.run_until_done(timeout_s=120)
        s = pipe.summary()
    finally:
        pipe.shutdown()
    _identity(s)
    assert s['model_resets'] == 1 and len(s['segments']) == 2
    assert s['last_reset'] == (
        'reset service' if how != 'vehicle' else 'vehicle changed to bmw_i3_2014_epa'
    )
    c = resample(load_cycle(short_cycle), 10.0)
    total_km = simulate(load_vehicle('bmw_i3_2014'), c.time_s, c.speed_mps).distance_m[-1] / 1e3
    # the distance since the reset, and the run's total over both segments
    assert 0 < s['distance_km'] < 0.9 * total_km
    assert s['distance_all_segments_km'] == pytest.approx(total_km, rel=0.02)
    text = format_summary(s)
    assert "since the model's last reset" in text and '2 segments' in text, text


# --- stalls ------------------------------------------------------------------------------------
def test_a_window_of_rejected_samples_is_a_stall_not_a_hang(ros_context, short_cycle):
    """Every sample rejected (the model's grade limit lowered after the start check): the run
    ends within the stall time with an error naming the stage and the reason."""
    from rclpy.parameter import Parameter

    from bev_energy_model.pipeline.builders import build_pipeline

    pipe = build_pipeline(
        {'cycle_player': {'cycle': str(short_cycle), **SHORT}}, context=ros_context
    )
    try:
        pipe.nodes['energy_model'].set_parameters([Parameter('max_grade_rad', value=0.01)])
        t0 = time.monotonic()
        ok = pipe.run_until_done(timeout_s=600, stall_s=1.0)
        took = time.monotonic() - t0
        s = pipe.summary()
    finally:
        pipe.shutdown()
    assert not ok and took < 30, took
    err = s['error']
    assert err.startswith('stalled: no stage made progress for ') and 'energy_model' in err
    assert 'grade_too_large: 64' in err and 'flow-control window' in err, err
    _identity(s)
    assert s['rejected_by_model'] == 64 and s['powertrain_states'] == 0


def test_cycle_is_checked_against_the_models_effective_limits(ros_context, short_cycle):
    from bev_energy_model.pipeline.builders import build_pipeline

    for overrides, frag in [
        ({'energy_model': {'max_grade_rad': 0.01}}, 'energy_model:max_grade_rad'),
        ({'energy_model': {'max_speed_mps': 5.0}}, 'energy_model:max_speed_mps'),
        ({'energy_model': {'max_accel_mps2': 0.5}}, 'energy_model:max_accel_mps2'),
        ({'energy_model': {'max_gap_s': 0.05}}, 'energy_model:max_gap_s'),
    ]:
        o = {'cycle_player': {'cycle': str(short_cycle)}}
        for k, v in overrides.items():
            o.setdefault(k, {}).update(v)
        with pytest.raises(StartupError) as ei:
            build_pipeline(o, context=ros_context)
        assert frag in str(ei.value) and 'the model would' in str(ei.value), ei.value


def _bev(*args, timeout=300, **kw):
    return subprocess.run(
        ['bev', *map(str, args)], capture_output=True, text=True, timeout=timeout, **kw
    )


def test_bev_run_stalls_end_in_seconds(short_cycle, tmp_path):
    """Flow control that never acknowledges: a source that never starts, acknowledgements of
    the wrong type (a traceback before: one topic with two types)."""
    t0 = time.monotonic()
    p = _bev(
        'run',
        '--cycle',
        short_cycle,
        '--out',
        tmp_path / 'a',
        '--no-record',
        '-p',
        'cycle_player:flow_control_topic:=nobody',
    )
    took = time.monotonic() - t0
    assert p.returncode == 1 and 'Traceback' not in p.stderr, p.stderr
    assert 'stalled: no stage made progress' in p.stderr and "a publisher on 'nobody'" in p.stderr
    assert took < 60, took
    s = json.loads((tmp_path / 'a' / 'summary.json').read_text())
    assert s['samples_published'] == 0 and s['lost_samples'] == 0
    p = _bev(
        'run',
        '--cycle',
        short_cycle,
        '--out',
        tmp_path / 'b',
        '--no-record',
        '-p',
        'cycle_player:flow_control_topic:=pack/truth',
        '-p',
        'cycle_player:flow_control_type:=soc_estimate',
    )
    lines = [ln for ln in p.stderr.splitlines() if 'error' in ln.lower()]
    assert p.returncode == 2 and len(lines) == 1 and 'incompatible type' in lines[0], p.stderr
    assert 'Traceback' not in p.stderr


# --- Ctrl-C ------------------------------------------------------------------------------------
def _wait_for_messages(topic, n, timeout=60.0):
    """Until a probe (in a context of its own: subscriptions only, no chain publisher) has
    received ``n`` PowertrainState messages on ``topic``."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    from bev_energy_model.nodes.common import data_qos
    from bev_msgs.msg import PowertrainState

    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('probe_sub', context=ctx)
    got = []
    try:
        node.create_subscription(PowertrainState, topic, got.append, data_qos())
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        return spin_until(ex, lambda: len(got) >= n, timeout)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)


@pytest.mark.parametrize('sigints', [1, 2])
def test_ctrl_c_summary_counts_are_honest(tmp_path, sigints):
    """Ctrl-C (once, or twice back to back) mid-run: exit 130, and a summary - when there is
    one - whose counts add up (it printed "0 published, -1481 lost")."""
    out = tmp_path / 'o'
    proc = subprocess.Popen(
        ['bev', 'run', '--cycle', 'udds', '--repeat', '20', '--out', str(out), '--no-record'],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert _wait_for_messages('/powertrain_state', 200)
        for _ in range(sigints):
            proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130 and 'Traceback' not in stderr, stderr
    if (out / 'summary.json').exists():
        s = json.loads((out / 'summary.json').read_text())
        _identity(s)
        assert s['samples_published'] >= 200 and 'interrupted' in s['error']
        assert f'{s["samples_published"]} published = ' in stdout
    else:
        assert sigints == 2  # the second Ctrl-C may stop the summary itself


# --- cross-talk --------------------------------------------------------------------------------
def test_second_pipeline_on_the_domain_is_refused(short_cycle):
    """Two pipelines in one process with two contexts are two DDS participants, as two
    processes are: the second is refused at its start, naming the topic and the way out (the
    first, running meanwhile in another process, stops too: test_two_bev_runs_on_one_domain)."""
    import rclpy
    from rclpy.context import Context

    from bev_energy_model.pipeline.builders import build_pipeline

    ctxs = [Context(), Context()]
    for c in ctxs:
        rclpy.init(context=c)
    try:
        o = {'cycle_player': {'cycle': str(short_cycle), **SHORT}}
        a = build_pipeline(o, context=ctxs[0])
        try:
            t0 = time.monotonic()
            with pytest.raises(StartupError) as ei:
                build_pipeline(o, context=ctxs[1])
            assert time.monotonic() - t0 < 30
        finally:
            a.shutdown()
        msg = str(ei.value)
        assert msg.startswith('another process publishes on /') and 'ROS_DOMAIN_ID=' in msg
        assert 'give each its own' in msg and '\n' not in msg, msg
    finally:
        for c in ctxs:
            rclpy.shutdown(context=c)


def test_foreign_drive_samples_during_the_run_stop_it(ros_context, short_cycle):
    import rclpy
    from rclpy.context import Context

    from bev_energy_model.nodes.common import data_qos
    from bev_energy_model.pipeline.builders import build_pipeline
    from bev_msgs.msg import DriveSample, PowertrainState

    other = Context()
    rclpy.init(context=other)
    pipe = build_pipeline(
        {'cycle_player': {'cycle': str(short_cycle), 'repeat': 50, **SHORT}}, context=ros_context
    )
    foreign = []
    try:

        def on_state(msg):
            if msg.sequence == 200 and not foreign:  # a stranger appears mid-run
                n = rclpy.create_node('stranger', context=other)
                n.create_publisher(DriveSample, 'drive_sample', data_qos())
                foreign.append(n)

        pipe.monitor.create_subscription(PowertrainState, 'powertrain_state', on_state, data_qos())
        ok = pipe.run_until_done(timeout_s=300)
        s = pipe.summary()
    finally:
        pipe.shutdown()
        for n in foreign:
            n.destroy_node()
        rclpy.shutdown(context=other)
    assert foreign and not ok
    assert s['error'].startswith('another process publishes on /drive_sample'), s['error']
    assert s['samples_published'] < 50 * 601


def _foreign_message(topic):
    """A message of another pipeline on ``topic`` that our stages would reject if they took it
    (non-finite values), so that taking one would show in the counts."""
    from sensor_msgs.msg import BatteryState

    from bev_msgs.msg import DriveSample, PowertrainState

    nan = float('nan')
    if topic == 'drive_sample':
        return DriveSample, DriveSample(sequence=7, speed_mps=nan)
    if topic == 'powertrain_state':
        return PowertrainState, PowertrainState(sequence=7, battery_current_a=nan)
    return BatteryState, BatteryState(voltage=nan, current=nan)


@pytest.mark.parametrize('topic', ['drive_sample', 'powertrain_state', 'pack/battery_state'])
def test_messages_of_another_pipeline_are_dropped_unused(ros_context, short_cycle, topic):
    """Discovery showed the stranger too late for the start check: the first of its messages
    that reaches a stage is dropped (the DDS writer's sample numbers are not our publisher's)
    and ends the run with the cross-talk error; none of them is modelled, rejected or fed to
    the EKF, and our own counts add up."""
    import rclpy
    from rclpy.context import Context

    from bev_energy_model.nodes.common import data_qos
    from bev_energy_model.pipeline.builders import build_pipeline
    from bev_msgs.msg import PowertrainState

    other = Context()
    rclpy.init(context=other)
    pipe = build_pipeline(
        {'cycle_player': {'cycle': str(short_cycle), 'repeat': 50, **SHORT}}, context=ros_context
    )
    stranger = []
    sent = []
    cls, msg = _foreign_message(topic)
    try:

        def on_state(state):
            if state.sequence == 200 and not stranger:  # a stranger appears mid-run
                n = rclpy.create_node('stranger', context=other)
                stranger.append((n, n.create_publisher(cls, topic, data_qos())))
            elif stranger and not sent and stranger[0][1].get_subscription_count() > 0:
                for _ in range(5):
                    stranger[0][1].publish(msg)
                sent.append(5)

        pipe.monitor.create_subscription(PowertrainState, 'powertrain_state', on_state, data_qos())
        ekf = pipe.nodes['soc_ekf']
        ok = pipe.run_until_done(timeout_s=300)
        s = pipe.summary()
    finally:
        pipe.shutdown()
        for n, _ in stranger:
            n.destroy_node()
        rclpy.shutdown(context=other)
    assert sent and not ok
    assert s['error'].startswith(f'another process publishes on /{topic}: '), s['error']
    assert 'did not publish (dropped, none used)' in s['error'], s['error']
    dropped = s['foreign_messages_dropped']
    assert all(set(v) == {f'/{topic}'} for v in dropped.values()), dropped
    assert 1 <= max(v[f'/{topic}'] for v in dropped.values()) <= 5, dropped
    _identity(s)
    assert s['rejected_by_model'] == 0 and s['samples_failed'] == 0, s
    assert s['samples_published'] < 50 * 601
    assert not ekf.counters, ekf.counters  # nothing of the stranger's rejected: never taken


def _crossed_run_ok(code, err, out):
    """One of two `bev run`s that both started (slow discovery): it either stopped with the
    cross-talk error (exit 1; it dropped the other's messages, used none), or never took any of
    the other's messages (exit 0 at the end, 130 on our Ctrl-C); its own counts add up."""
    assert 'Traceback' not in err, err[-2000:]
    s = json.loads((out / 'summary.json').read_text())
    _identity(s)
    if code == 1:
        errs = [ln for ln in err.splitlines() if 'error:' in ln]
        assert any('another process publishes' in ln for ln in errs), err[-2000:]
        assert any('ROS_DOMAIN_ID' in ln for ln in errs), err[-2000:]
        assert 'another process publishes' in s['error'], s['error']
        assert s.get('foreign_messages_dropped') or s.get('foreign_samples'), s
    else:
        assert code in (0, 130), (code, err[-2000:])
        # a message of the other run that reached this one is dropped and ends it (exit 1);
        # on Ctrl-C the summary may still list one that arrived with the signal
        assert code == 130 or not s.get('foreign_messages_dropped'), s
    return s


def test_two_bev_runs_on_one_domain(short_cycle, tmp_path):
    """The second `bev run` on the domain refuses to start (exit 2, one line naming the topic
    and ROS_DOMAIN_ID) without feeding the first; the first goes on and says it saw a foreign
    publisher come and go.  When endpoint discovery is slower than the second's start window
    (FOREIGN_SETTLE_S; seen in about one full-suite run in three on this loaded 2-core
    machine), both start: then a run that receives a message of the other drops it unused and
    stops with the cross-talk error (exit 1), and a run that received none ends as usual -
    never a silent mix-up."""
    out = tmp_path / 'a'
    first = subprocess.Popen(
        [
            'bev',
            'run',
            '--cycle',
            str(short_cycle),
            '--repeat',
            '500',
            '--out',
            str(out),
            '--no-record',
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert _wait_for_messages('/powertrain_state', 100)
        second = _bev(
            'run', '--cycle', short_cycle, '--out', tmp_path / 'b', '--no-record', timeout=120
        )
        if second.returncode != 2:  # discovery was slower than the second's start window
            _crossed_run_ok(second.returncode, second.stderr, tmp_path / 'b')
            if first.poll() is None:
                first.send_signal(signal.SIGINT)
            _, err1 = first.communicate(timeout=120)
            _crossed_run_ok(first.returncode, err1, out)
            return
        assert first.poll() is None, first.communicate()[1][-2000:]
        first.send_signal(signal.SIGINT)
        _, err1 = first.communicate(timeout=120)
    finally:
        if first.poll() is None:
            first.kill()
    errs = [ln for ln in second.stderr.splitlines() if 'error' in ln]
    assert second.returncode == 2 and 'Traceback' not in second.stderr, second.stderr
    assert len(errs) == 1 and 'another process publishes on /' in errs[0], second.stderr
    assert 'ROS_DOMAIN_ID' in errs[0] and not (tmp_path / 'b' / 'summary.json').exists()
    assert first.returncode == 130 and 'Traceback' not in err1, err1[-2000:]
    s = json.loads((out / 'summary.json').read_text())
    _identity(s)
    assert s['foreign_publishers_seen_s'] and s['rejected_by_model'] == 0
    assert s['model_resets'] == 0 and 'time_base_restarts' not in s  # nothing of it got in
