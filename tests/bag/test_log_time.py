"""The recorder's log time (issue 12, item 8): a drive played faster than real time, recorded
with ``log_time:=header``, spans the drive's own time in the bag (Foxglove and PlotJuggler plot
on log time), and ``bev bag info`` says which time base the log times are."""

import subprocess
import sys

import pytest
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64

from bev_energy_model.bag import BagReader
from bev_energy_model.bag.reader import info
from bev_energy_model.nodes.common import data_qos, s_to_stamp
from bev_msgs.msg import DriveSample


def _record(rig, tmp_path, log_time):
    from bev_energy_model.nodes.recorder_node import RecorderNode

    out = tmp_path / f'bag_{log_time}'
    rec = rig.add(
        RecorderNode,
        'recorder',
        output=str(out),
        topics='drive_sample:bev_msgs/msg/DriveSample,value:std_msgs/msg/Float64',
        log_time=log_time,
    )
    pub = rig.probe.create_publisher(DriveSample, 'drive_sample', data_qos(1000))
    vpub = rig.probe.create_publisher(Float64, 'value', data_qos(1000))
    assert rig.spin(lambda: pub.get_subscription_count() and vpub.get_subscription_count())
    t0 = 1_700_000_000.0
    for i in range(500):  # 50 s of drive at 10 Hz, published in a few milliseconds
        m = DriveSample(sequence=i, speed_mps=1.0)
        m.header.stamp = s_to_stamp(t0 + 0.1 * i)
        pub.publish(m)
        if i % 100 == 50:  # a message without a header, after sample i was recorded
            rig.spin(lambda n=i: rec.stats()['topics'].get('/drive_sample', 0) > n, 10.0)
            vpub.publish(Float64(data=float(i)))
            rig.spin(lambda n=i // 100: rec.stats()['topics'].get('/value', 0) > n, 10.0)
    assert rig.spin(lambda: rec.stats()['topics'].get('/drive_sample', 0) == 500, 20.0)
    rec.close()
    return out, t0


def test_header_log_time_spans_the_drive(rig, tmp_path):
    out, t0 = _record(rig, tmp_path, 'header')
    with BagReader(out) as r:
        assert r.duration_ns == pytest.approx(49.9e9, abs=1e3)
        assert r.start_ns == pytest.approx(t0 * 1e9, abs=1e3)
        last = None
        for m in r.messages():
            if m.topic == '/drive_sample':
                st = deserialize_message(m.data, DriveSample).header.stamp
                assert m.log_time_ns == st.sec * 10**9 + st.nanosec
                last = m.log_time_ns
            else:  # no header: the latest log time written before it
                assert m.log_time_ns == last
    code, text = info(out)['log_time']
    assert code == 'header_stamp'
    cli = subprocess.run(
        [sys.executable, '-m', 'bev_energy_model.cli', 'bag', 'info', str(out)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert cli.returncode == 0, cli.stderr
    assert "log time:   header stamps: the data's own time" in cli.stdout


def test_receive_log_time_is_the_default_and_says_so(rig, tmp_path):
    out, _ = _record(rig, tmp_path, 'receive')
    with BagReader(out) as r:
        assert r.duration_ns < 30e9  # the seconds it took, not the drive's 50 s
    assert info(out)['log_time'][0] == 'receive_system_clock'
