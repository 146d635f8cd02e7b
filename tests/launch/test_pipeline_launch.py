"""Runs the launch_testing test tests/launch/launch_pipeline.py with launch_testing's runner
(``launch_test``): pipeline.launch.py as five processes, to its own end (issue 12).  Skipped
where launch_testing is not installed."""

import os
from pathlib import Path
import shutil
import subprocess
import xml.etree.ElementTree as ET

import pytest

HERE = Path(__file__).resolve().parent

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        shutil.which('launch_test') is None,
        reason='launch_testing is not installed (make setup builds the ROS 2 tools from '
        '../shared/vendor/ros2-jazzy-tools or ROS2_TOOLS_SRC; a stock Jazzy install has it)',
    ),
]


def _essentials(log: str) -> str:
    """The lines that say how the run ended (the player's exit, every stage's end, warnings,
    errors, the test results), then the tail: the tail alone hid which stage lost what."""
    keys = ('exiting', 'shut down', 'queued', 'WARN', 'ERROR', 'Error', 'FAIL', 'closed')
    lines = [ln for ln in log.splitlines() if any(k in ln for k in keys)]
    return '\n'.join(lines[-80:]) + '\n[...]\n' + log[-4000:]


def _run_launch_test(tmp_path, samples: int, args: str = '') -> str:
    env = dict(
        os.environ,
        BEV_LAUNCH_TEST_OUT=str(tmp_path),
        BEV_LAUNCH_TEST_SAMPLES=str(samples),
        BEV_LAUNCH_TEST_ARGS=args,
        PYTHONUNBUFFERED='1',
    )
    xml = tmp_path / 'junit.xml'
    r = subprocess.run(
        ['launch_test', str(HERE / 'launch_pipeline.py'), '--junit-xml', str(xml)],
        capture_output=True,
        text=True,
        timeout=400,
        env=env,
    )
    log = r.stdout + r.stderr
    (tmp_path / 'launch_test.log').write_text(log)  # the whole run, for a post-mortem
    assert r.returncode == 0, _essentials(log)
    cases = ET.parse(xml).getroot().iter('testcase')
    names = sorted(c.get('name') for c in cases)
    assert names == [
        'test_every_process_exited_0_at_the_end_of_the_drive',
        'test_the_bag_holds_the_whole_chain',
        'test_the_launch_ends_by_itself',
    ], log[-3000:]
    assert 'Traceback' not in log, _essentials(log)
    return log


def test_pipeline_launch_runs_the_drive_to_its_end(tmp_path):
    _run_launch_test(tmp_path, 2400)


def test_pipeline_launch_loses_nothing_when_the_player_ends_with_the_drive_in_flight(tmp_path):
    """The player publishes all 800 samples at once and exits at once (window 800, exit_wait_s
    0): the chain may still have most of them queued when the drive ends (how many depends on
    the machine).  Each stage then finishes its queue before the next one is stopped, and the bag
    holds every sample on every topic (stopping the three stages at once, measured here: 428
    estimates of 800).  The drain itself: tests/ros/test_drain.py."""
    _run_launch_test(tmp_path, 800, 'window:=800 exit_wait_s:=0.0')
