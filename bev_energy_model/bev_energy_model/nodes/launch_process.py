"""The ``ros2 launch`` process itself under SIGINT: no KeyboardInterrupt at a random bytecode.

launch (Jazzy) handles SIGINT from its event loop: the interpreter writes the signal's number
to a socket (``signal.set_wakeup_fd``, launch's ``AsyncSafeSignalManager``) and the loop calls
its handler (log 'user interrupted with ctrl-c', signal every process, shut down).  But it
leaves Python's default SIGINT handler in place, which also raises KeyboardInterrupt wherever
the main thread happens to be, and relies on ``except KeyboardInterrupt: continue`` around its
loop.  A second SIGINT that lands while the first one's KeyboardInterrupt is being handled
escapes that: measured here, Ctrl-C twice (two SIGINTs to the process group, as the tests send
them) once made ``ros2 launch`` exit 2 (ros2cli's code for KeyboardInterrupt) before it had
logged or forwarded anything; a burst of 50 SIGINTs 0.2 ms apart to ``ros2 launch`` of a
``sleep 30`` hung it in 13 of 15 runs (a KeyboardInterrupt inside one of its tasks) and killed
it with -2 and a traceback from logging's atexit in the other 2.

:func:`quiet_sigint_in_ros2_launch` (called by our launch files) replaces the default handler,
in the ``ros2 launch`` command line process only, by one that raises nothing: the wake-up
socket still carries every signal to launch's own handler, which does all the work.  At exit
SIGINT is ignored (the interpreter's finalization would put the default disposition back and a
late signal would kill the process with -2 after a clean end).  Same burst with it: 15 of 15
exited 0.  Other processes that run a launch (launch_testing, a test that embeds a
LaunchService) keep their handler: they go on after the launch, and their own Ctrl-C must still
interrupt them.

Imports neither rclpy nor launch.
"""

from __future__ import annotations

import atexit
import os
import signal
import sys
import threading

_installed = False


def _no_keyboard_interrupt(signum, frame) -> None:
    # The interpreter has written signum to launch's wake-up socket already; launch acts on it.
    return None


def _ignore_from_now_on() -> None:
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except (ValueError, OSError):  # not the main thread at exit: nothing to do
        pass


def is_ros2_launch(argv=None) -> bool:
    """Whether this process is the ``ros2 launch`` command line tool."""
    argv = sys.argv if argv is None else argv
    return bool(argv) and os.path.basename(argv[0]) == 'ros2' and list(argv[1:2]) == ['launch']


def quiet_sigint_in_ros2_launch(argv=None) -> bool:
    """In the ``ros2 launch`` process (main thread, Python's default SIGINT handler still in
    place): make SIGINT raise nothing, launch's handler alone acts on it, and ignore it at exit.
    Returns whether it did (False: another process, another handler, or not the main thread)."""
    global _installed
    if _installed:
        return True
    if not is_ros2_launch(argv) or threading.current_thread() is not threading.main_thread():
        return False
    if signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        return False  # someone chose a handler (or SIG_IGN): theirs
    signal.signal(signal.SIGINT, _no_keyboard_interrupt)
    atexit.register(_ignore_from_now_on)  # runs before the finalization resets the handler
    _installed = True
    return True
