"""The life cycle of a node process: SIGINT / SIGTERM however many arrive
(:class:`ShutdownSignals`), ``start_when_matched``, the standard ``main()`` (:func:`run_node`:
spin, flush, close, destroy, in that order) and logging that works while the context goes away
(:func:`log_info` / :func:`log_warn` / :func:`log_error`)."""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from typing import Any, Callable, Dict, List, Optional, Tuple

import rclpy

from bev_energy_model.errors import StartupError
from bev_energy_model.nodes.common import parse_topic_counts, unmatched_outputs

_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_STOP_BYTE = 0  # written to the wake-up pipe by ShutdownSignals.uninstall (no signal is 0)
#: a SIGINT this long [s] after the first signal is Ctrl-C again (ShutdownSignals.insisting)
INSIST_AFTER_S = 0.3


def signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f'signal {signum}'


class ShutdownSignals:
    """SIGINT / SIGTERM end a process cleanly, however many arrive and whenever they arrive.

    rclpy's own handlers (``rclpy.init``'s default) shut every context down from a background
    thread the moment a signal arrives, and SIGINT also raises KeyboardInterrupt wherever the
    main thread happens to be.  Measured with the real tools: the executor, building its wait
    set at that moment, dies with ``RCLError: failed to initialize wait set: the given context
    is not valid`` (the SIGTERM race); the shutdown messages find the rosout publisher's context
    invalid; and a second SIGINT (Ctrl-C twice; ``timeout -s INT``, which launch forwards as a
    second one) interrupts ``destroy_node`` or the recorder's ``writer.close()``: a traceback,
    exit -2 and a bag without footer or metadata.yaml.

    Here instead: ``install()`` (before ``rclpy.init(signal_handler_options=NO)``) sets Python
    handlers that raise nothing, and the interpreter writes each signal's number to a pipe
    (``signal.set_wakeup_fd``) that a small thread reads: it notes the signal, logs it (the first
    one: shutting down; later ones: already shutting down, ignored) and triggers a guard
    condition so that the executor's wait returns.  The main loop (``run_node``) sees
    ``requested`` between two callbacks, the node finishes its work (``close()``) while the
    context is valid, and the context is shut down last, by the process itself.
    """

    def __init__(self):
        self.received: List[int] = []
        self._times: List[float] = []  # time.monotonic() of each received signal
        self._t0: Optional[float] = None  # when the shutdown was asked for
        self.reason: Optional[str] = None
        self._by_signal = False
        self._event = threading.Event()  # set with the reason
        self._installed = False
        self._old: Dict[int, Any] = {}
        self._old_fd = -1
        self._r = self._w = -1
        self._thread: Optional[threading.Thread] = None
        self._gc = None
        self._logger = None
        # a signal's log line and its entry in ``received`` go together: describe() (the main
        # thread's last line) never sees the one without the other
        self._lock = threading.Lock()

    @property
    def requested(self) -> bool:
        return self.reason is not None

    @property
    def installed(self) -> bool:
        return self._installed

    def install(self) -> bool:
        """Take over SIGINT and SIGTERM; False (nothing changed) outside the main thread."""
        if self._installed:
            return True
        if threading.current_thread() is not threading.main_thread():
            return False
        r, w = os.pipe()
        os.set_blocking(w, False)
        for sig in _SIGNALS:
            self._old[sig] = signal.signal(sig, self._on_signal)
        self._old_fd = signal.set_wakeup_fd(w, warn_on_full_buffer=False)
        self._r, self._w = r, w
        self._installed = True
        self._thread = threading.Thread(target=self._wake_loop, name='bev-signals', daemon=True)
        self._thread.start()
        from bev_energy_model.nodes import EARLY_SIGNALS

        for signum in EARLY_SIGNALS:  # while the executable was importing
            self._note(signum)
        EARLY_SIGNALS.clear()
        return True

    def attach(self, node) -> None:
        """Log through ``node`` and wake its executor on a signal."""
        self._logger = node.get_logger()
        self._gc = node.create_guard_condition(lambda: None)
        if self.requested:
            self._gc.trigger()

    def request(self, reason: str) -> None:
        """Ask for a shutdown without a signal (e.g. a player at the end of its cycle)."""
        if self.reason is None:
            self._t0 = time.monotonic()
            self.reason = reason
        self._event.set()
        gc = self._gc
        if gc is not None:
            gc.trigger()

    def wait(self, timeout_s: float) -> bool:
        """Sleep up to ``timeout_s``, less when a shutdown is requested; True if it is."""
        self._event.wait(timeout_s)
        return self.requested

    def insisting(self) -> Optional[int]:
        """A signal that insists on an end now, or None: after the one that asked for the
        shutdown (or after the request), a SIGTERM (launch escalates to it 5 s after its SIGINT,
        and to SIGKILL 5 s later) or a SIGINT more than INSIST_AFTER_S later - Ctrl-C pressed
        again, not the SIGINT that launch forwards a few milliseconds after the terminal's."""
        with self._lock:
            if self._t0 is None:
                return None
            first = 1 if self._by_signal else 0
            for signum, t in list(zip(self.received, self._times))[first:]:
                if signum == signal.SIGTERM or t - self._t0 > INSIST_AFTER_S:
                    return signum
        return None

    def describe(self) -> str:
        """What ended the process, for the last log line."""
        with self._lock:
            names = [signal_name(s) for s in self.received]
        if self.reason is None:
            return 'the context was shut down'
        if not names or (self._by_signal and len(names) == 1):
            return self.reason
        if self._by_signal:
            return (
                f'{self.reason} ({len(names)} signals: {", ".join(names)}; the later ones '
                'were ignored)'
            )
        return f'{self.reason} (then {", ".join(names)}, ignored)'

    def uninstall(self) -> None:
        """Stop the wake-up thread and forget the node (before it is destroyed).  The Python
        handlers stay: a signal from now until the process exits is ignored, not fatal."""
        self._gc = None
        self._logger = None
        if self._thread is not None:
            try:
                os.write(self._w, bytes([_STOP_BYTE]))
            except OSError:
                pass
            self._thread.join(timeout=2.0)
            self._thread = None

    # -- internals ------------------------------------------------------------------------------
    @staticmethod
    def _on_signal(signum, frame) -> None:
        # The interpreter has written signum to the wake-up pipe already; the thread acts on it.
        # Nothing here may raise: this runs between any two bytecodes of the main thread.
        return None

    def _wake_loop(self) -> None:
        while True:
            try:
                data = os.read(self._r, 64)
            except OSError:
                return
            if not data:
                return
            for signum in data:
                if signum == _STOP_BYTE:
                    return
                self._note(signum)

    def _note(self, signum: int) -> None:
        with self._lock:
            self._note_locked(signum)

    def _note_locked(self, signum: int) -> None:
        # log first, then let the main thread see it: the log stays in the order it happened
        name = signal_name(signum)
        first = self.reason is None
        logger = self._logger
        if logger is not None:
            try:
                if first:
                    logger.info(f'{name} received: shutting down')
                elif self.received:
                    logger.warn(
                        f'{name} received again (signal {len(self.received) + 1}): already '
                        'shutting down; ignored until the node has finished'
                    )
                else:
                    logger.info(
                        f'{name} received while shutting down ({self.reason}): ignored '
                        'until the node has finished'
                    )
            except Exception:  # noqa: BLE001 - logging may be gone at interpreter exit
                pass
        self.received.append(signum)
        self._times.append(time.monotonic())
        if first:
            self._t0 = self._times[-1]
            self.reason = name
            self._by_signal = True
            self._event.set()
        gc = self._gc
        if gc is not None:
            try:
                gc.trigger()
            except Exception:  # noqa: BLE001 - destroyed meanwhile: nothing left to wake
                pass


#: how long a node process may spend at its end on the input already queued [s]
DRAIN_BUDGET_S = 30.0


def _take(sub):
    """The oldest message queued on ``sub`` as rclpy's take gives it, or None."""
    try:
        with sub.handle:
            return sub.handle.take_message(sub.msg_type, sub.raw)
    except Exception:  # noqa: BLE001 - destroyed meanwhile: nothing to take
        return None


def _deliver(node, sub, got) -> None:
    from rclpy.subscription import Subscription

    message_only = (
        getattr(sub, '_callback_type', Subscription.CallbackType.MessageOnly)
        == Subscription.CallbackType.MessageOnly
    )
    try:
        sub.callback(*((got[0],) if message_only else got))
    except Exception as exc:  # noqa: BLE001 - one bad message must not stop the end
        log_error(node, f'at the end, a message on {sub.topic_name} failed: {exc!r}')


def drain_subscriptions(node, budget_s: float = DRAIN_BUDGET_S, held=()) -> Tuple[int, bool]:
    """At the end of a process (a shutdown was requested): run the callbacks of every message
    already queued on the node's subscriptions, round robin (one per subscription and pass, as
    the executor would interleave them), until a pass finds every queue empty or ``budget_s``
    has passed.  ``held``: (subscription, taken message) pairs taken off their queues before
    (the oldest of each, see ``_wait_for_outputs``): they go first.  Timers do not run (a
    player must not publish more).  Returns (messages taken, whether the queues were found
    empty).

    Without it, a stage stopped while its input was queued lost that input: a launch whose
    player ended with 800 samples in flight recorded 428 estimates of 800 (measured here).  A
    live source keeps publishing while this runs; the first pass that finds nothing ends it."""
    end = time.monotonic() + budget_s
    taken = 0
    for sub, got in held:
        _deliver(node, sub, got)
        taken += 1
    while time.monotonic() < end:
        progress = False
        for sub in list(node.subscriptions):
            got = _take(sub)
            if got is None:
                continue
            taken += 1
            _deliver(node, sub, got)
            progress = True
        if not progress:
            return taken, True
    return taken, False


def drain_while_upstream(node, signals: ShutdownSignals) -> int:
    """At a stop, with ``stop_after_upstream_s`` > 0: go on processing input until no earlier
    stage publishes to this node (no publisher matched on its ``upstream_subscriptions``), at
    most that long, ended early by an insisting signal (:meth:`ShutdownSignals.insisting`).
    Returns the messages processed meanwhile.

    A Ctrl-C reaches every process of a launch at once: each stage drained what it had queued
    and exited, while the stage before it was still publishing what it made of its own queue -
    those messages reached nobody downstream (measured: a Ctrl-C 4 s into a launch recorded 1
    pack sample and 0 SOC estimates for its drive samples).  An earlier stage that finishes
    waits for its messages to be acknowledged (flush_publishers) before it leaves, so once its
    publisher is gone everything it sent is queued here, and one more pass takes it."""
    if not node.has_parameter('stop_after_upstream_s'):
        return 0
    budget = float(node.get_parameter('stop_after_upstream_s').value)
    subs = list(getattr(node, 'upstream_subscriptions', ()) or ())
    if budget <= 0 or not subs or not node.context.ok():
        return 0

    def publishing() -> List[str]:
        out = []
        for sub in subs:
            try:
                n = sub.get_publisher_count()
            except Exception:  # noqa: BLE001 - destroyed meanwhile
                continue
            if n:
                out.append(f'{sub.topic_name} ({n})')
        return out

    still = publishing()
    if not still:
        return 0
    t0 = time.monotonic()
    log_info(
        node,
        f'waiting up to {budget:g} s for the earlier stages to finish: {", ".join(still)} '
        'still publishing (Ctrl-C again or SIGTERM: stop waiting)',
    )
    taken = 0
    why = None
    while True:
        n, _ = drain_subscriptions(node, budget_s=max(0.0, t0 + budget - time.monotonic()))
        taken += n
        still = publishing()
        if not still:
            n, _ = drain_subscriptions(node)  # what came with their last acknowledgements
            taken += n
            break
        insisted = signals.insisting()
        if insisted is not None:
            why = f'{signal_name(insisted)} received'
            break
        if time.monotonic() - t0 >= budget:
            why = f'not within {budget:g} s'
            break
        time.sleep(0.005)
    if why is None:
        log_info(
            node,
            f'the earlier stages finished after {time.monotonic() - t0:.2f} s '
            f'({taken} messages processed meanwhile)',
        )
    else:
        log_warn(
            node,
            f'{why}: stopping with {", ".join(still)} still publishing '
            f'({taken} messages processed meanwhile; what they send from now on is not)',
        )
    return taken


#: how long a node process waits at its end for its subscribers' acknowledgements [s]
FLUSH_BUDGET_S = 10.0


#: one wait of :func:`flush_publishers` on one publisher [s]: rclpy holds the GIL for the
#: whole of ``wait_for_all_acked`` (measured: a Python thread ran 1 time in a 2 s wait instead
#: of ~2000), so a long wait froze the signal thread - the log of a Ctrl-C then came 10 s late
FLUSH_SLICE_S = 0.02


def flush_publishers(
    node, budget_s: float = FLUSH_BUDGET_S, stop: Optional[Callable[[], bool]] = None
) -> List[str]:
    """Wait (at most ``budget_s`` in all) until every reliable subscriber has acknowledged what
    this node published, so that a recorder still running gets the last messages before this
    process's writers go away.  Returns the topics still not acknowledged ([] when all were, or
    the context is gone); ``stop()`` true ends the wait early (run_node: another signal - in a
    launch's shutdown its SIGTERM escalation 5 s after the SIGINT, ahead of its SIGKILL at 10 s).
    (The data itself is delivered at once; the acknowledgements follow the writer's heartbeats:
    measured here 0 to 1.7 s after the last message on a quiet machine.  A sample the transport
    dropped is only delivered by a retransmission, which needs the writer alive: with 3 s, a
    launch test on a machine at load 6 on 2 cores lost 21 of 2,400 soc_estimate from the bag.
    A queue that is acknowledged returns at once, so the budget costs nothing when all is well.)
    The wait is cut in slices of FLUSH_SLICE_S so that other threads run meanwhile."""
    from rclpy.duration import Duration

    if not node.context.ok():
        return []
    end = time.monotonic() + budget_s
    pending = list(node.publishers)
    slice_ = Duration(nanoseconds=int(FLUSH_SLICE_S * 1e9))
    while pending:
        still = []
        for pub in pending:
            try:
                if not pub.wait_for_all_acked(slice_):
                    still.append(pub)
            except Exception:  # noqa: BLE001 - a destroyed or best-effort publisher: nothing
                pass
        pending = still
        if not pending or time.monotonic() >= end or (stop is not None and stop()):
            break
    return [p.topic_name for p in pending]


def _log_anyway(node, level: str, text: str, alive: Optional[bool]) -> None:
    import rclpy.logging

    try:
        if node.context.ok() if alive is None else alive:
            logger = node.get_logger()
        else:
            logger = rclpy.logging.get_logger(f'{node.get_name()}.shutdown')
        # one call site per level: rclpy refuses a call site whose severity changes
        if level == 'error':
            logger.error(text)
        elif level == 'warn':
            logger.warning(text)
        else:
            logger.info(text)
    except Exception:  # noqa: BLE001 - logging may be gone at interpreter exit
        print(text, file=sys.stderr)


def log_info(node, text: str, alive: Optional[bool] = None) -> None:
    """Log through the node while its context is valid, else through a logger without a rosout
    publisher (the node's would print 'Failed to publish log message to rosout: publisher's
    context is invalid').  ``alive``: whether the context is valid, when the caller knows (an
    on_shutdown callback must not ask: the context's lock is held then)."""
    _log_anyway(node, 'info', text, alive)


def log_warn(node, text: str, alive: Optional[bool] = None) -> None:
    """As :func:`log_info`, level WARN."""
    _log_anyway(node, 'warn', text, alive)


def log_error(node, text: str, alive: Optional[bool] = None) -> None:
    """As :func:`log_info`, level ERROR."""
    _log_anyway(node, 'error', text, alive)


#: a stop requested while a stage waits for its outputs with input queued: how much longer it
#: waits for them before it processes that input anyway [s]
MATCH_AT_STOP_BUDGET_S = 10.0


def _matched(node, counts) -> Tuple[List[str], int]:
    """(the unmatched outputs as text, the matched subscriptions counted up to each n)."""
    pubs = {p.topic_name: p for p in node.publishers}
    have = 0
    for topic, n in counts:
        pub = pubs.get(node.resolve_topic_name(topic))
        have += min(n, pub.get_subscription_count() if pub is not None else 0)
    return unmatched_outputs(node, counts), have


def _wait_for_outputs(node, signals: ShutdownSignals) -> list:
    """``start_when_matched``: the node takes no input (is not spun: its input stays queued in
    DDS, reliable) until its outputs are matched, or a signal asks to stop.

    A stop while it waits, with input queued (a launch whose player published the whole drive
    and ended before the model's outputs were matched: the launch stops the model, which took
    its 800 samples at once and published the first 25 states before the pack simulator's
    subscription was matched - a CI run's bag had 775 of 800), does not process that input
    into outputs nobody receives yet: the stage goes on waiting, up to MATCH_AT_STOP_BUDGET_S,
    until its outputs are matched, another signal arrives (Ctrl-C again) or a subscriber that
    was matched goes away (the chain is being stopped as a whole); then its end processes the
    input.  With nothing queued it stops at once.  Returns the messages taken to look (the
    oldest of each subscription's queue), for ``drain_subscriptions`` to process first."""
    if not node.has_parameter('start_when_matched'):
        return []
    counts = parse_topic_counts(node.get_parameter('start_when_matched').value)
    missing = unmatched_outputs(node, counts)
    if not missing:
        return []
    node.get_logger().info(f'waiting for subscribers before taking input: {", ".join(missing)}')
    t0 = time.monotonic()
    while missing and not signals.requested:
        signals.wait(0.01)
        missing = unmatched_outputs(node, counts)
    if not missing:
        node.get_logger().info(f'outputs matched after {time.monotonic() - t0:.2f} s: starting')
        return []
    held = []
    for sub in list(node.subscriptions):
        got = _take(sub)
        if got is not None:
            held.append((sub, got))
    if not held:
        return []  # nothing queued: nothing is lost by stopping now
    missing, best = _matched(node, counts)
    node.get_logger().info(
        f'{signals.describe()} while waiting for subscribers, with input queued: waiting up to '
        f'{MATCH_AT_STOP_BUDGET_S:g} s more for {", ".join(missing)}, so that it reaches them '
        '(Ctrl-C again or SIGTERM: stop waiting)'
    )
    t1 = time.monotonic()
    why = f'not matched within {MATCH_AT_STOP_BUDGET_S:g} s'
    while missing and time.monotonic() < t1 + MATCH_AT_STOP_BUDGET_S:
        insisted = signals.insisting()
        if insisted is not None:
            why = f'{signal_name(insisted)} received'
            break
        time.sleep(0.01)
        missing, have = _matched(node, counts)
        if have < best:
            why = 'a matched subscriber went away (the chain is stopping)'
            break
        best = have
    if not missing:
        node.get_logger().info(
            f'outputs matched after {time.monotonic() - t0:.2f} s: processing the queued input'
        )
    else:
        node.get_logger().warning(
            f'{why}: processing the queued input with {", ".join(missing)} unmatched '
            '(what they would have received is lost to them)'
        )
    return held


def init_process(args: Optional[List[str]] = None) -> ShutdownSignals:
    """rclpy.init for a process that ends on SIGINT / SIGTERM through ShutdownSignals (not
    rclpy's handlers, see there).  Returns the signals: ``attach(node)`` one node to be woken,
    stop the main loop when ``requested``, and call :func:`end_process` last."""
    from rclpy.signals import SignalHandlerOptions

    signals = ShutdownSignals()
    own = signals.install()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO if own else None)
    return signals


def _race_filter(previous):
    """sys.unraisablehook that drops 'Signal N ignored due to race condition' for SIGINT /
    SIGTERM: switching them to SIG_IGN while one is on its way (a burst) makes the interpreter
    print that as a traceback - the signal is meant to be ignored, and a log with a traceback
    reads as a crash."""

    def hook(unraisable):
        exc = unraisable.exc_value
        if isinstance(exc, OSError) and any(
            f'Signal {int(s)} ignored due to race condition' in str(exc) for s in _SIGNALS
        ):
            return
        previous(unraisable)

    return hook


def end_process(signals: ShutdownSignals) -> None:
    """After the nodes are finished and destroyed: stop the wake-up thread, ignore further
    signals - the interpreter's finalization puts the default handlers back, and a signal there
    would kill the process with -2 after a clean shutdown - and shut the context down.

    ``rclpy.shutdown(uninstall_handlers=False)``: its default uninstalls rclpy's handlers, which
    (rclpy 7.1, even when none were installed, ``SignalHandlerOptions.NO``) sets SIGINT and
    SIGTERM to SIG_DFL and back to what they were, two system calls apart (strace of
    ``rclpy.shutdown()``: ``rt_sigaction(SIGINT, SIG_DFL)``, ``rt_sigaction(SIGINT, <old>)``).
    A signal of a burst that lands between the two kills the process with -2: a recorder that
    had finished its bag and logged its clean shutdown died so in a CI run."""
    signals.uninstall()
    try:
        if signals.installed:
            sys.unraisablehook = _race_filter(sys.unraisablehook)
            for sig in _SIGNALS:
                signal.signal(sig, signal.SIG_IGN)
    finally:
        if rclpy.ok():
            rclpy.shutdown(uninstall_handlers=False)


def run_node(node_factory: Callable[[List[str]], Any], args: Optional[List[str]] = None) -> int:
    """Standard main(): init, build the node (a StartupError prints one line and exits 2), spin
    until SIGINT / SIGTERM (any number of them, see ShutdownSignals) or until the node sets
    ``exit_reason``, then finish: process the input still queued (:func:`drain_subscriptions`),
    call the node's ``release_pending()`` if it has one (what waited for more input is made with
    what arrived), wait for the subscribers to acknowledge the last messages,
    ``close()`` the node (the recorder finishes its bag), destroy it and shut the context down,
    in that order.  A requested shutdown exits 0 (or the node's ``exit_code``)."""
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    signals = init_process(args)
    node = None
    executor = None
    held: list = []
    try:
        if signals.requested:  # a signal while the executable was still starting
            print(f'{signals.describe()} before the node started: not starting', file=sys.stderr)
            return 0
        try:
            node = node_factory(args)
        except StartupError as exc:
            print(f'error: {exc}', file=sys.stderr)
            return 2
        signals.attach(node)
        held = _wait_for_outputs(node, signals)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        try:
            while not signals.requested and executor.context.ok():
                executor.spin_once()
                why = getattr(node, 'exit_reason', None)
                if why:
                    signals.request(why)
        except (KeyboardInterrupt, ExternalShutdownException):
            # only without our handlers (not the main thread) or after an outside shutdown
            pass
    finally:
        if node is not None:
            if node.context.ok():
                taken, empty = drain_subscriptions(node, held=held)
                if not empty:
                    log_warn(
                        node,
                        f'input still arriving after {DRAIN_BUDGET_S:g} s at the end '
                        f'({taken} messages processed meanwhile): stopping with the rest unread',
                        None,
                    )
                elif taken:
                    log_info(node, f'processed the {taken} messages still queued', None)
                drain_while_upstream(node, signals)
                # what waits for input that will not come now (the EKF's last range updates
                # waiting for a model calibration, the arrival estimates for a later drive
                # sample) is made with what has arrived - before the acknowledgement wait, so a
                # recorder still running gets it (the in-process pipeline does the same at its
                # end; without it a launch lost the last range estimates of a drive)
                release = getattr(node, 'release_pending', None)
                if release is not None:
                    try:
                        release()
                    except Exception as exc:  # noqa: BLE001 - the bag must still be finished
                        log_error(node, f'at the end, release_pending failed: {exc!r}')
            unacked = flush_publishers(node, stop=lambda: signals.insisting() is not None)
            if unacked:
                insisted = signals.insisting()
                why = (
                    f'{signal_name(insisted)} received'
                    if insisted is not None
                    else f'not within {FLUSH_BUDGET_S:g} s'
                )
                log_warn(
                    node,
                    f'not every subscriber acknowledged the last messages ({why}; '
                    f'{", ".join(unacked)}): a recorder may miss the last of them',
                    None,
                )
            close = getattr(node, 'close', None)
            if close:
                close()
            log_info(node, f'shut down: {signals.describe()}')
            signals.uninstall()
            if executor is not None:
                executor.remove_node(node)
                executor.shutdown()
            node.destroy_node()
        end_process(signals)
    # after close(): finishing the bag may fail too (a full disk)
    return int(getattr(node, 'exit_code', 0) or 0)
