"""A Ctrl-C while a node executable is still starting (importing its modules; ros2 launch
interrupted at once): no KeyboardInterrupt traceback from the middle of an import, exit 0,
and the log says the node was not started (nodes/__init__.py, process.run_node)."""

from pathlib import Path
import signal
import subprocess
import time

from ament_index_python.packages import get_package_prefix
import pytest


@pytest.mark.parametrize('exe', ['recorder_node', 'ekf_node'])
def test_sigint_while_starting_exits_cleanly(tmp_path, exe):
    path = Path(get_package_prefix('bev_energy_model')) / 'lib' / 'bev_energy_model' / exe
    args = (
        [str(path), '--ros-args', '-p', f'output:={tmp_path / "bag"}']
        if exe == ('recorder_node')
        else [str(path)]
    )
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    time.sleep(0.3)  # deliberately early: the imports take longer than this
    proc.send_signal(signal.SIGINT)
    try:
        out, _ = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
        pytest.fail(f'{exe} ignored the SIGINT:\n{out}')
    assert proc.returncode == 0, out
    assert 'Traceback' not in out and 'KeyboardInterrupt' not in out, out
    assert 'SIGINT before the node started: not starting' in out or 'shut down: SIGINT' in out
