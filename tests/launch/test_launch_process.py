"""nodes/launch_process.py: in the ``ros2 launch`` process SIGINT raises no KeyboardInterrupt
(launch's own handler, fed by its wake-up socket, does the work) and is ignored at exit; every
other process keeps its handler.  The launch end to end: test_ros2_launch_signals.py."""

import signal
import subprocess
import sys
import textwrap

from bev_energy_model.nodes import launch_process


def test_only_the_ros2_launch_command_line_is_recognised():
    assert launch_process.is_ros2_launch(['/opt/ros/bin/ros2', 'launch', 'pkg', 'x.launch.py'])
    assert not launch_process.is_ros2_launch(['ros2', 'run', 'pkg', 'node'])
    assert not launch_process.is_ros2_launch(['/usr/bin/launch_test', 'x.py'])
    assert not launch_process.is_ros2_launch(['pytest'])
    assert not launch_process.is_ros2_launch([])


def test_another_process_keeps_its_handler():
    before = signal.getsignal(signal.SIGINT)
    assert launch_process.quiet_sigint_in_ros2_launch() is False  # pytest is not ros2 launch
    assert signal.getsignal(signal.SIGINT) is before


AS_ROS2_LAUNCH = textwrap.dedent(
    """
    import atexit, os, signal, sys, time
    from bev_energy_model.nodes import launch_process

    # registered first, so it runs after launch_process's own at-exit step
    def _at_exit():
        ignored = signal.getsignal(signal.SIGINT) == signal.SIG_IGN
        print('ignored at exit:', ignored, flush=True)

    atexit.register(_at_exit)
    sys.argv = ['/usr/bin/ros2', 'launch', 'bev_energy_model', 'pipeline.launch.py']
    {setup}
    r, w = os.pipe()
    os.set_blocking(w, False)
    signal.set_wakeup_fd(w, warn_on_full_buffer=False)  # as launch's AsyncSafeSignalManager does
    n = 0
    t_end = time.monotonic() + 0.2
    while time.monotonic() < t_end:  # a burst while the main thread runs Python code
        os.kill(os.getpid(), signal.SIGINT)
        n += 1
    os.set_blocking(r, False)
    woken = len(os.read(r, 1 << 20))
    print(f'sent {{n}}, woken {{woken > 0}}', flush=True)
    """
)


def _run(setup):
    return subprocess.run(
        [sys.executable, '-c', AS_ROS2_LAUNCH.format(setup=setup)],
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_in_ros2_launch_sigint_raises_nothing_and_still_wakes_launch():
    r = _run('assert launch_process.quiet_sigint_in_ros2_launch()')
    assert r.returncode == 0, r.stdout + r.stderr
    assert 'KeyboardInterrupt' not in r.stderr, r.stderr
    assert 'woken True' in r.stdout, r.stdout  # launch's handler still hears every signal
    assert 'ignored at exit: True' in r.stdout, r.stdout


def test_without_it_the_first_sigint_raises():
    """The control: the same burst with Python's default handler dies of KeyboardInterrupt."""
    r = _run('pass')
    assert r.returncode != 0 and 'KeyboardInterrupt' in r.stderr, r.stdout + r.stderr
