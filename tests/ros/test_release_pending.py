"""process.run_node's end (release_pending): what a node process holds back for input that will
not come now is made with what has arrived before the process ends - the EKF's range updates
waiting for a model calibration (a launch stops the model first: the calibrations of the drive's
last windows never come, and the bag lost the last range estimates: 51 of 81 in a clean-clone
run)."""

from pathlib import Path
import signal
import subprocess

from ament_index_python.packages import get_package_prefix
import pytest

from bev_energy_model.nodes.common import data_qos, s_to_stamp

pytestmark = pytest.mark.ros

N = 300  # 30 s at 10 Hz
T0 = 5000.0


def test_the_ekf_process_publishes_its_waiting_range_updates_at_its_end(rig):
    from sensor_msgs.msg import BatteryState

    from bev_msgs.msg import DriveSample, ModelCalibration, RangeEstimate

    exe = Path(get_package_prefix('bev_energy_model')) / 'lib' / 'bev_energy_model' / 'ekf_node'
    args = ['--ros-args', '-p', 'soc0:=0.8', '-p', 'range_every_n:=10']
    args += ['-p', 'calibration_delay_s:=5.0']
    proc = subprocess.Popen(
        [str(exe), *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    try:
        got = []
        rig.probe.create_subscription(RangeEstimate, 'range_estimate', got.append, data_qos())
        pubs = {
            'drive': rig.publisher('drive_sample', DriveSample),
            'meas': rig.publisher('pack/battery_state', BatteryState),
            'cal': rig.publisher('model_calibration', ModelCalibration),
        }
        assert rig.spin(
            lambda: (
                all(p.get_subscription_count() >= 1 for p in pubs.values())
                and rig.probe.count_publishers('range_estimate') >= 1
            ),
            timeout=60.0,
        ), 'ekf_node did not match its topics'
        for k in range(N):
            st = s_to_stamp(T0 + 0.1 * k)
            d = DriveSample(sequence=k, speed_mps=10.0)
            d.header.stamp = st
            pubs['drive'].publish(d)
            m = BatteryState(voltage=370.0, current=-20.0, temperature=20.0)
            m.header.stamp = st
            pubs['meas'].publish(m)
            if k == 49:  # one calibration only (the model stopped): the rest wait for more
                c = ModelCalibration(consumption_wh_per_km=150.0, consumption_std_wh_per_km=2.0)
                c.reference_cycle = 'hwfet'
                c.header.stamp = st
                pubs['cal'].publish(c)
        from rclpy.duration import Duration

        for p in pubs.values():
            assert p.wait_for_all_acked(Duration(seconds=20.0))
        # the ranges less than 5 s after the calibration's stamp (4.9 s) come out while it runs
        # (10: steps 1, 10, ..., 90); the rest wait for a later calibration
        assert rig.spin(lambda: len(got) >= 10, timeout=30.0)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
        assert proc.returncode == 0, out
        assert rig.spin(lambda: len(got) == 1 + N // 10, timeout=20.0), (len(got), out)
        stamps = [g.header.stamp.sec + g.header.stamp.nanosec * 1e-9 for g in got]
        assert stamps == sorted(stamps) and stamps[-1] == pytest.approx(T0 + 0.1 * (N - 1))
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
