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


def test_pipeline_launch_runs_the_drive_to_its_end(tmp_path):
    env = dict(os.environ, BEV_LAUNCH_TEST_OUT=str(tmp_path), PYTHONUNBUFFERED='1')
    xml = tmp_path / 'junit.xml'
    r = subprocess.run(
        ['launch_test', str(HERE / 'launch_pipeline.py'), '--junit-xml', str(xml)],
        capture_output=True,
        text=True,
        timeout=400,
        env=env,
    )
    log = r.stdout + r.stderr
    assert r.returncode == 0, log[-6000:]
    cases = ET.parse(xml).getroot().iter('testcase')
    names = sorted(c.get('name') for c in cases)
    assert names == [
        'test_every_process_exited_0_at_the_end_of_the_drive',
        'test_the_bag_holds_the_whole_chain',
        'test_the_launch_ends_by_itself',
    ], log[-3000:]
    assert 'Traceback' not in log, log[-6000:]
