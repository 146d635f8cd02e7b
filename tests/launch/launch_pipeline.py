"""launch_testing test of pipeline.launch.py (issue 12), run with launch_testing's own runner:

    BEV_LAUNCH_TEST_OUT=DIR launch_test tests/launch/launch_pipeline.py

(tests/launch/test_pipeline_launch.py does that: the pytest plugins of launch_testing and
launch_pytest in Jazzy do not load under pytest 9, see pytest.ini.)

The five nodes as processes over a short drive (the first 240 s of UDDS; BEV_LAUNCH_TEST_SAMPLES
at 10 Hz) at max speed, recorded, with the launch arguments in BEV_LAUNCH_TEST_ARGS on top.
While it runs: the launch ends by itself (exit_at_end) - every process exits without a
Shutdown from the test.  After it: every process exited 0, the launch shut down for 'end of
the drive', and the bag holds the whole chain: samples in = samples out on every per-sample
topic, the EKF converged on the measurements alone with no time-base restart and the
in-process accuracy (ideal pack: SOC error below 1e-4, 100 % inside 3 sigma), the bag spans
the drive's own time.
"""

import math
import os
from pathlib import Path
import time
import unittest

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import EmitEvent, IncludeLaunchDescription, RegisterEventHandler, TimerAction
from launch.event_handlers import OnShutdown
from launch.events import Shutdown
from launch.launch_description_sources import PythonLaunchDescriptionSource
import launch_testing
import launch_testing.actions
import launch_testing.asserts

N = int(os.environ.get('BEV_LAUNCH_TEST_SAMPLES', '2400'))  # samples at 10 Hz
# extra launch arguments, 'name:=value' separated by spaces (test_pipeline_launch.py: the player
# ends with the whole drive in flight: window:=N exit_wait_s:=0)
EXTRA_ARGS = dict(
    a.split(':=', 1) for a in os.environ.get('BEV_LAUNCH_TEST_ARGS', '').split() if ':=' in a
)
WATCHDOG_S = float(os.environ.get('BEV_LAUNCH_TEST_WATCHDOG_S', '240'))
PROCESSES = ('cycle_player_node', 'model_node', 'pack_sim_node', 'ekf_node', 'recorder_node')
PER_SAMPLE = (
    '/drive_sample',
    '/powertrain_state',
    '/model/battery_state',
    '/energy_totals',
    '/pack/truth',
    '/pack/battery_state',
    '/soc_estimate',
    '/ekf/battery_state',
)


def _short_udds(path: Path) -> Path:
    from bev_energy_model.core.cycles import load_cycle, resample

    cyc = resample(load_cycle('udds'), 10.0)
    rows = ['time_s,speed_mps'] + [
        f'{t:.1f},{v:.6f}' for t, v in zip(cyc.time_s[:N], cyc.speed_mps[:N])
    ]
    path.write_text('\n'.join(rows) + '\n')
    return path


def generate_test_description():
    out = Path(os.environ['BEV_LAUNCH_TEST_OUT'])
    out.mkdir(parents=True, exist_ok=True)
    bag = out / 'bag'
    result = {'shutdown': None}

    def on_shutdown(event, context):
        if result['shutdown'] is None:
            result['shutdown'] = event.reason

    launch_file = Path(get_package_share_directory('bev_energy_model')) / 'launch'
    return (
        LaunchDescription(
            [
                RegisterEventHandler(OnShutdown(on_shutdown=on_shutdown)),
                IncludeLaunchDescription(
                    PythonLaunchDescriptionSource(str(launch_file / 'pipeline.launch.py')),
                    launch_arguments={
                        'cycle': str(_short_udds(out / f'udds_{N // 10}s.csv')),
                        'max_speed': 'true',
                        'record': str(bag),
                        **EXTRA_ARGS,
                    }.items(),
                ),
                # a watchdog: the launch must end by itself long before this
                TimerAction(
                    period=WATCHDOG_S,
                    actions=[EmitEvent(event=Shutdown(reason='test watchdog'))],
                ),
                launch_testing.actions.ReadyToTest(),
            ]
        ),
        {'bag': bag, 'result': result},
    )


class TestTheDrive(unittest.TestCase):
    def test_the_launch_ends_by_itself(self, proc_info, result):
        # the player, then the chain; then the launch shuts down, which stops the recorder.
        # (This test must end before the launch does: launch_testing counts a launch that
        # ends first as 'stopped before tests completed'; the recorder's exit is checked after.)
        for name in PROCESSES[:-1]:
            proc_info.assertWaitForShutdown(process=name, timeout=WATCHDOG_S)
        end = time.monotonic() + 30.0
        while result['shutdown'] is None and time.monotonic() < end:
            time.sleep(0.01)
        self.assertEqual(result['shutdown'], 'end of the drive')


@launch_testing.post_shutdown_test()
class TestAfterTheDrive(unittest.TestCase):
    def test_every_process_exited_0_at_the_end_of_the_drive(self, proc_info, result):
        launch_testing.asserts.assertExitCodes(proc_info)
        self.assertEqual(result['shutdown'], 'end of the drive')

    def test_the_bag_holds_the_whole_chain(self, bag):
        from bev_energy_model.bag import BagReader
        from bev_energy_model.bag.reader import info
        from bev_energy_model.nodes.diagnostics import values_of

        self.assertTrue((bag / 'metadata.yaml').is_file())
        with BagReader(bag) as r:
            self.assertTrue(r.has_summary)
            counts = {t: i.count for t, i in r.topics.items()}
            self.assertEqual({t: counts.get(t) for t in PER_SAMPLE}, dict.fromkeys(PER_SAMPLE, N))
            self.assertEqual(counts['/range_estimate'], 1 + N // 10)
            truth, est, ekf = {}, [], None
            for m in r.messages(
                topics=['/pack/truth', '/soc_estimate', '/diagnostics'], deserialize=True
            ):
                if m.topic == '/diagnostics':
                    for st in m.msg.status:
                        if st.hardware_id == 'soc_ekf':
                            ekf = values_of(st)
                    continue
                stamp = m.msg.header.stamp.sec * 10**9 + m.msg.header.stamp.nanosec
                if m.topic == '/pack/truth':
                    truth[stamp] = m.msg.soc
                else:
                    est.append((stamp, m.msg))
        # every estimate on a measurement, none on the model current, no restart
        self.assertTrue(all(e.current_measured for _, e in est))
        self.assertIsNotNone(ekf)
        self.assertEqual(ekf['time_base_restarts'], '0')
        self.assertEqual(ekf['model_current_steps'], '0')
        err = [e.soc - truth[s] for s, e in est]
        rmse = math.sqrt(sum(x * x for x in err) / len(err))
        sigma3 = [3.0 * math.sqrt(max(e.soc_variance, 0.0)) for _, e in est]
        inside = sum(abs(x) <= s3 + 1e-9 for x, s3 in zip(err, sigma3)) / len(err)
        print(f'launch: SOC RMSE {rmse:.6f}, inside 3 sigma {inside:.1%}, samples {len(est)}')
        self.assertLess(rmse, 1e-4)
        self.assertEqual(inside, 1.0)
        self.assertEqual(est[-1][1].status, 0)  # STATUS_OK: converged
        # the drive's own time: the bag spans the drive (plus the few seconds of
        # /diagnostics before the player started: they carry the wall clock's stamps)
        d = info(bag)
        self.assertEqual(d['log_time'][0], 'header_stamp')
        self.assertGreaterEqual(d['duration_s'], (N - 1) * 0.1)
        self.assertLess(d['duration_s'], (N - 1) * 0.1 + 30.0)
