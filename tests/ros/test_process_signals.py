"""ShutdownSignals.insisting (nodes/process.py): which later signal cuts the end's waits short
(for the subscribers of a stage's outputs, for their acknowledgements).  A SIGTERM does (launch
escalates to it 5 s after its SIGINT, and SIGKILLs 5 s later), Ctrl-C pressed again does; the
SIGINT launch forwards milliseconds after the terminal's own does not.  Fed through the signal
thread's own entry point (_note), with the clock moved by hand."""

import signal

import pytest

from bev_energy_model.nodes import process


@pytest.fixture
def clock(monkeypatch):
    now = [1000.0]
    monkeypatch.setattr(process.time, 'monotonic', lambda: now[0])
    return now


def test_the_signal_that_asked_does_not_insist(clock):
    s = process.ShutdownSignals()
    s._note(signal.SIGINT)
    assert s.requested and s.insisting() is None


def test_launch_forwarding_the_terminals_sigint_does_not_insist(clock):
    s = process.ShutdownSignals()
    s._note(signal.SIGINT)
    clock[0] += 0.005
    s._note(signal.SIGINT)
    assert s.insisting() is None


def test_ctrl_c_again_insists(clock):
    s = process.ShutdownSignals()
    s._note(signal.SIGINT)
    clock[0] += process.INSIST_AFTER_S + 0.1
    s._note(signal.SIGINT)
    assert s.insisting() == signal.SIGINT


def test_sigterm_after_the_first_insists_at_once(clock):
    s = process.ShutdownSignals()
    s._note(signal.SIGINT)
    s._note(signal.SIGTERM)
    assert s.insisting() == signal.SIGTERM


def test_sigterm_that_asked_does_not_insist(clock):
    s = process.ShutdownSignals()
    s._note(signal.SIGTERM)
    assert s.insisting() is None


def test_after_a_request_a_signal_insists_as_after_a_signal(clock):
    s = process.ShutdownSignals()
    s.request('end of cycle')
    assert s.insisting() is None
    clock[0] += 0.01
    s._note(signal.SIGINT)  # e.g. launch stopping the player that is ending anyway
    assert s.insisting() is None
    clock[0] += process.INSIST_AFTER_S
    s._note(signal.SIGINT)
    assert s.insisting() == signal.SIGINT


def test_the_race_warning_of_ignoring_a_signal_is_dropped_and_nothing_else():
    """end_process switches SIGINT / SIGTERM to SIG_IGN while a burst may still be on its way;
    the interpreter reports a signal caught in between as an unraisable 'Signal 2 ignored due
    to race condition' traceback (measured: 11 in 300 exits under a burst) - dropped; any other
    unraisable still reaches the previous hook."""
    from types import SimpleNamespace

    seen = []
    hook = process._race_filter(seen.append)
    for exc in (
        OSError('Signal 2 ignored due to race condition'),
        OSError('Signal 15 ignored due to race condition'),
    ):
        hook(SimpleNamespace(exc_value=exc))
    assert seen == []
    other = SimpleNamespace(exc_value=OSError('Signal 10 ignored due to race condition'))
    hook(other)
    boom = SimpleNamespace(exc_value=RuntimeError('boom'))
    hook(boom)
    assert seen == [other, boom]


END_PROCESS = """
import os
import rclpy
from bev_energy_model.nodes.process import end_process, init_process

def spy():
    os.write(1, b'uninstall_signal_handlers called\\n')

if SPY:
    rclpy.uninstall_signal_handlers = spy  # what rclpy.shutdown() calls by default
s = init_process([])
os.write(1, b'MARK end_process\\n')
end_process(s)
os.write(1, b'MARK done\\n')
"""


def _end_process_run(tmp_path, prefix=(), spy=True):
    import subprocess
    import sys

    script = tmp_path / 'end_process.py'
    script.write_text(f'SPY = {spy}\n' + END_PROCESS)
    return subprocess.run(
        [*prefix, sys.executable, str(script)], capture_output=True, text=True, timeout=60
    )


def test_the_end_does_not_uninstall_rclpys_handlers(tmp_path):
    """rclpy.shutdown()'s default uninstalls rclpy's signal handlers, which sets SIGINT and
    SIGTERM to SIG_DFL and back (strace, rclpy 7.1): a signal in between killed a recorder with
    -2 after its clean shutdown.  None of them are installed (SignalHandlerOptions.NO), so the
    end does not call it."""
    r = _end_process_run(tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert 'MARK done' in r.stdout and 'uninstall_signal_handlers called' not in r.stdout


def test_no_default_action_from_the_end_on(tmp_path):
    """At the system-call level (strace): from end_process on, SIGINT and SIGTERM are never
    given their default action (which kills the process) - only SIG_IGN."""
    import re
    import shutil

    if shutil.which('strace') is None:
        pytest.skip('strace is not installed')
    trace = tmp_path / 'trace.txt'
    r = _end_process_run(
        tmp_path, ('strace', '-f', '-e', 'trace=rt_sigaction,write', '-o', str(trace)), spy=False
    )
    assert r.returncode == 0, r.stdout + r.stderr
    text = trace.read_text()
    after = text[text.index('MARK end_process') :]
    calls = re.findall(
        r'rt_sigaction\((SIGINT|SIGTERM), \{sa_handler=([A-Z_]+|0x[0-9a-f]+)', after
    )
    assert calls, after
    assert all(h == 'SIG_IGN' for _, h in calls), calls
