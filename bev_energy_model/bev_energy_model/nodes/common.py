"""Shared plumbing of the bev-energy nodes: parameters, QoS, time stamps, safe callbacks.

The nodes are thin wrappers around ``bev_energy_model.core``; everything here is ROS glue.
Parameters that several nodes declare are specified once here (``vehicle_param``,
``soc0_param``, ``qos_depth_param``, ``time_jump_reset_param``, ``max_gap_param``, the
``check_vehicle`` validator); each node passes the description of what the value does in it.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import os
import signal
import sys
import threading
import time
import traceback
from typing import Any, Callable, Dict, Iterable, List, Optional, Sequence

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
import rclpy
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterException,
)
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from bev_energy_model.bag import qos as qosmod
from bev_energy_model.errors import StartupError  # the nodes and commands import it from here

# --- QoS --------------------------------------------------------------------------------------


def data_qos(depth: int = qosmod.DATA_DEPTH) -> QoSProfile:
    """The data chain (drive samples -> powertrain -> pack -> EKF): reliable, keep-last ``depth``,
    volatile (defined once, in ``bag.qos.data_profile``; bags store the same profile).  Depth is
    large so that a burst is buffered rather than dropped."""
    return qosmod.rclpy_profile(qosmod.data_profile(depth))


def latched_qos() -> QoSProfile:
    """Status topics a late subscriber must still see (e.g. end of cycle): reliable,
    transient-local, depth 1."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


def clock_qos() -> QoSProfile:
    """/clock as rosbag2's player publishes it (rclcpp::ClockQoS): best effort, keep-last 1."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.VOLATILE,
    )


# --- time -------------------------------------------------------------------------------------


def stamp_to_s(stamp) -> float:
    """builtin_interfaces/Time -> seconds (float)."""
    return stamp.sec + stamp.nanosec * 1e-9


def s_to_stamp(t_s: float, msg_cls=None):
    """Seconds -> builtin_interfaces/Time, rounded to the nearest nanosecond."""
    from builtin_interfaces.msg import Time

    ns = int(round(t_s * 1e9))
    out = (msg_cls or Time)()
    out.sec, out.nanosec = divmod(ns, 1_000_000_000)
    return out


# --- parameters -------------------------------------------------------------------------------

_PTYPE = {
    bool: ParameterType.PARAMETER_BOOL,
    int: ParameterType.PARAMETER_INTEGER,
    float: ParameterType.PARAMETER_DOUBLE,
    str: ParameterType.PARAMETER_STRING,
}


@dataclass
class Param:
    """One declared parameter: name, default (its Python type is the parameter type), unit,
    description, an optional inclusive [lo, hi] range, an optional validator returning an error
    string (or None), and whether it can change at run time."""

    name: str
    default: Any
    description: str
    unit: str = ''
    lo: Optional[float] = None
    hi: Optional[float] = None
    choices: Sequence[str] = ()
    validate: Optional[Callable[[Any], Optional[str]]] = None
    read_only: bool = False

    def descriptor(self) -> ParameterDescriptor:
        text = self.description + (f' [{self.unit}]' if self.unit else '')
        if self.choices:
            text += ' (one of: ' + ', '.join(self.choices) + ')'
        d = ParameterDescriptor(
            name=self.name,
            type=_PTYPE[type(self.default)],
            description=text,
            read_only=self.read_only,
        )
        if self.lo is not None or self.hi is not None:
            lo = -sys.float_info.max if self.lo is None else self.lo
            hi = sys.float_info.max if self.hi is None else self.hi
            if isinstance(self.default, float):
                d.floating_point_range = [
                    FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)
                ]
            elif isinstance(self.default, int) and not isinstance(self.default, bool):
                d.integer_range = [
                    IntegerRange(
                        from_value=int(max(lo, -(2**63))), to_value=int(min(hi, 2**63 - 1)), step=0
                    )
                ]
        return d

    def check(self, value) -> Optional[str]:
        """Reason the value is invalid, or None.  (rclpy checks type and range itself; this
        repeats them so that the reason is readable, and adds choices and the validator.)"""
        want = type(self.default)
        if want is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if not isinstance(value, want) or (want is int and isinstance(value, bool)):
            return (
                f'{self.name} must be of type {want.__name__}, '
                f'got {type(value).__name__} ({value!r})'
            )
        if want is float and not math.isfinite(value):
            return f'{self.name} must be finite, got {value!r}'
        if self.lo is not None and value < self.lo:
            return f'{self.name}={value!r} is below the minimum {self.lo} {self.unit}'.rstrip()
        if self.hi is not None and value > self.hi:
            return f'{self.name}={value!r} is above the maximum {self.hi} {self.unit}'.rstrip()
        if self.choices and value not in self.choices:
            return f'{self.name}={value!r} is not one of {", ".join(self.choices)}'
        if self.validate is not None:
            return self.validate(value)
        return None


# --- parameters shared by several nodes (one spec each; the description names what it acts on)


def check_vehicle(value: str) -> Optional[str]:
    """Validator of a ``vehicle`` parameter: the preset name or YAML path must load."""
    from bev_energy_model.core.vehicle import PresetError, load_vehicle

    try:
        load_vehicle(value)
    except (PresetError, OSError) as exc:
        return f'vehicle: {exc}'
    return None


def vehicle_param(description: str, read_only: bool = True) -> Param:
    """``vehicle``: the preset name or YAML path the node loads (validated by loading it)."""
    return Param(
        'vehicle', 'bmw_i3_2014', description, validate=check_vehicle, read_only=read_only
    )


def _check_soc0(v: float) -> Optional[str]:
    return None if v == -1.0 or 0.0 <= v <= 1.0 else 'soc0 must be -1 or in [0, 1]'


def soc0_param(what: str, minus_one: str = "the preset's soc_initial") -> Param:
    """``soc0``: the initial SOC of ``what`` (0..1), or -1 for ``minus_one`` (by default the
    preset's soc_initial)."""
    return Param(
        'soc0',
        -1.0,
        f'initial {what}, applied at start and reset; -1 = {minus_one}',
        '1',
        lo=-1.0,
        hi=1.0,
        validate=_check_soc0,
    )


def qos_depth_param(
    description: str = 'queue depth of the data topics', default: int = qosmod.DATA_DEPTH
) -> Param:
    """``qos_depth``: keep-last depth of the node's data topics (read-only)."""
    return Param('qos_depth', default, description, lo=1, hi=1000000, read_only=True)


def time_jump_reset_param(effect: str) -> Param:
    """``time_jump_reset_s``: how far back a stamp must jump to count as a restart of time
    (a looped bag, restarted sim time) rather than a late sample; ``effect`` says what the node
    does then."""
    return Param(
        'time_jump_reset_s',
        1.0,
        f'a stamp this much earlier than the last {effect}',
        's',
        lo=0.0,
        hi=1e6,
    )


def max_gap_param(effect: str) -> Param:
    """``max_gap_s``: how far forward a stamp may jump and still be integrated as one step (a
    gap of missing samples); a longer jump (a paused log, a clock jump, 10^6 s of nothing)
    ``effect`` instead - a time-base restart, counted and reported like a jump back.  Default
    ``core.inputs.MAX_GAP_S`` in every node that has it (model, pack simulator, EKF)."""
    from bev_energy_model.core.inputs import MAX_GAP_S

    return Param(
        'max_gap_s',
        MAX_GAP_S,
        f'a stamp more than this after the last {effect}',
        's',
        lo=1e-3,
        hi=1e9,
    )


class ParamSet:
    """Declares a node's parameters with descriptors and validates every later change in an
    on-set callback.  The callback judges only the parameters this set owns and accepts the
    others (``use_sim_time`` and anything another component declared).  ``on_change(name, value)``
    is called after a change was accepted."""

    def __init__(
        self, node, params: Iterable[Param], on_change: Optional[Callable[[str, Any], None]] = None
    ):
        self._node = node
        self._params: Dict[str, Param] = {p.name: p for p in params}
        self._on_change = on_change
        self.values: Dict[str, Any] = {}
        for p in self._params.values():
            try:
                value = node.declare_parameter(p.name, p.default, p.descriptor()).value
            except InvalidParameterTypeException as exc:
                raise StartupError(
                    f'parameter {p.name}: wrong type ({exc}); expected {type(p.default).__name__}'
                ) from None
            except (InvalidParameterValueException, ParameterException) as exc:
                raise StartupError(f'parameter {p.name}: {exc}') from None
            reason = p.check(value)
            if reason:
                raise StartupError(f'parameter {reason}')
            self.values[p.name] = float(value) if isinstance(p.default, float) else value
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)

    def __getitem__(self, name):
        return self.values[name]

    def _on_set(self, params) -> SetParametersResult:
        for param in params:
            spec = self._params.get(param.name)
            if spec is None:
                continue  # not ours: accept
            reason = spec.check(param.value)
            if reason:
                self._node.get_logger().warn(f'rejected parameter change: {reason}')
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _post_set(self, params) -> None:
        for param in params:
            spec = self._params.get(param.name)
            if spec is None:
                continue
            value = float(param.value) if isinstance(spec.default, float) else param.value
            self.values[param.name] = value
            if self._on_change is not None:
                self._on_change(param.name, value)


# --- robustness -------------------------------------------------------------------------------


class Counters(dict):
    """Named counters (rejections by reason, etc.)."""

    def bump(self, key: str, n: int = 1) -> int:
        self[key] = self.get(key, 0) + n
        return self[key]


def guarded(node, counters: Counters, fn: Callable) -> Callable:
    """Wrap a callback so that an unexpected exception is logged and counted instead of killing
    ``spin()`` (rclpy re-raises callback exceptions from the executor)."""

    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except Exception as exc:  # noqa: BLE001 - last line of defence, counted and logged
            if not node.context.ok():
                return None  # Ctrl-C shut the context down under the callback: not a fault
            counters.bump('callback_exception')
            node.get_logger().error(
                f'{fn.__name__} failed ({type(exc).__name__}: {exc}); message dropped\n'
                + traceback.format_exc(limit=4),
                throttle_duration_sec=5.0,
            )
            return None

    wrapper.__name__ = getattr(fn, '__name__', 'callback')
    return wrapper


def battery_state(
    header,
    voltage_v: float,
    current_a: float,
    location: str,
    percentage: float = math.nan,
    charge_ah: float = math.nan,
    capacity_ah: float = math.nan,
    design_capacity_ah: float = math.nan,
    temperature_c: float = math.nan,
):
    """A sensor_msgs/BatteryState in its conventions: ``current_a`` is ours (+ = discharging)
    and is published negated (BatteryState: negative while discharging); percentage 0..1;
    fields that are not known stay NaN, as the message defines for unmeasured values."""
    from sensor_msgs.msg import BatteryState

    b = BatteryState()
    b.header = header
    b.voltage = float(voltage_v)
    b.current = -float(current_a)
    b.percentage = float(percentage)
    b.charge = float(charge_ah)
    b.capacity = float(capacity_ah)
    b.design_capacity = float(design_capacity_ah)
    b.temperature = float(temperature_c)
    b.power_supply_status = (
        BatteryState.POWER_SUPPLY_STATUS_DISCHARGING
        if current_a > 0.5
        else BatteryState.POWER_SUPPLY_STATUS_CHARGING
        if current_a < -0.5
        else BatteryState.POWER_SUPPLY_STATUS_NOT_CHARGING
    )
    b.power_supply_health = BatteryState.POWER_SUPPLY_HEALTH_GOOD
    b.power_supply_technology = BatteryState.POWER_SUPPLY_TECHNOLOGY_LION
    b.present = True
    b.location = location
    return b


def all_finite(msg, fields: Iterable[str]) -> bool:
    return all(math.isfinite(getattr(msg, f)) for f in fields)


def float_fields(msg_cls) -> List[str]:
    """Names of the float64/float32 fields of a message class."""
    types = msg_cls.get_fields_and_field_types()
    return [name for name, t in types.items() if t in ('double', 'float')]


# --- process life cycle -------------------------------------------------------------------------


def parse_topic_counts(value: str) -> List[tuple]:
    """'topic:n,topic:n' -> [(topic, n)]; ValueError on a malformed item."""
    out = []
    for item in [x.strip() for x in value.split(',') if x.strip()]:
        topic, sep, n = item.rpartition(':')
        if not sep or not topic or not n.isdigit():
            raise ValueError(f'{item!r} is not topic:count')
        out.append((topic, int(n)))
    return out


def _check_topic_counts(value: str) -> Optional[str]:
    try:
        parse_topic_counts(value)
    except ValueError as exc:
        return f'start_when_matched: {exc}'
    return None


#: appended to the PARAMS of the nodes between the player and the last stage (see run_node)
START_PARAMS = [
    Param(
        'start_when_matched',
        '',
        "take no input before these outputs have this many matched subscriptions, 'topic:n,...'"
        ' (separate processes: what is published before a later stage or the recorder is '
        "matched is lost); '' = at once",
        validate=_check_topic_counts,
        read_only=True,
    ),
]


def unmatched_outputs(node, counts) -> List[str]:
    """The ``(topic, n)`` of ``counts`` whose publisher on ``node`` has fewer than n matched
    subscriptions (matched at the writer: what it publishes from then on is delivered)."""
    pubs = {p.topic_name: p for p in node.publishers}
    missing = []
    for topic, n in counts:
        full = node.resolve_topic_name(topic)
        pub = pubs.get(full)
        have = pub.get_subscription_count() if pub is not None else 0
        if have < n:
            missing.append(f'{full} ({have} of {n})')
    return missing


_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_STOP_BYTE = 0  # written to the wake-up pipe by ShutdownSignals.uninstall (no signal is 0)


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
            self.reason = reason
        self._event.set()
        gc = self._gc
        if gc is not None:
            gc.trigger()

    def wait(self, timeout_s: float) -> bool:
        """Sleep up to ``timeout_s``, less when a shutdown is requested; True if it is."""
        self._event.wait(timeout_s)
        return self.requested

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
        if first:
            self.reason = name
            self._by_signal = True
            self._event.set()
        gc = self._gc
        if gc is not None:
            try:
                gc.trigger()
            except Exception:  # noqa: BLE001 - destroyed meanwhile: nothing left to wake
                pass


#: how long a node process waits at its end for its subscribers' acknowledgements [s]
FLUSH_BUDGET_S = 10.0


def flush_publishers(node, budget_s: float = FLUSH_BUDGET_S) -> bool:
    """Wait (at most ``budget_s`` in all) until every reliable subscriber has acknowledged what
    this node published, so that a recorder still running gets the last messages before this
    process's writers go away.  True when everything was acknowledged.  (The data itself is
    delivered at once; the acknowledgements follow the writer's heartbeats: measured here 0 to
    1.7 s after the last message on a quiet machine.  A sample the transport dropped is only
    delivered by a retransmission, which needs the writer alive: with 3 s, a launch test on a
    machine at load 6 on 2 cores lost 21 of 2,400 soc_estimate from the bag.  A queue that is
    acknowledged returns at once, so the budget costs nothing when all is well.)"""
    from rclpy.duration import Duration

    if not node.context.ok():
        return False
    end = time.monotonic() + budget_s
    ok = True
    for pub in list(node.publishers):
        left = end - time.monotonic()
        if left <= 0:
            return False
        try:
            ok = pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))) and ok
        except Exception:  # noqa: BLE001 - a destroyed or best-effort publisher: nothing to wait
            pass
    return ok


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


def _wait_for_outputs(node, signals: ShutdownSignals) -> None:
    """``start_when_matched``: the node takes no input (is not spun: its input stays queued in
    DDS, reliable) until its outputs are matched, or a signal asks to stop."""
    if not node.has_parameter('start_when_matched'):
        return
    counts = parse_topic_counts(node.get_parameter('start_when_matched').value)
    missing = unmatched_outputs(node, counts)
    if not missing:
        return
    node.get_logger().info(f'waiting for subscribers before taking input: {", ".join(missing)}')
    t0 = time.monotonic()
    while missing and not signals.requested:
        signals.wait(0.01)
        missing = unmatched_outputs(node, counts)
    if not missing:
        node.get_logger().info(f'outputs matched after {time.monotonic() - t0:.2f} s: starting')


def init_process(args: Optional[List[str]] = None) -> ShutdownSignals:
    """rclpy.init for a process that ends on SIGINT / SIGTERM through ShutdownSignals (not
    rclpy's handlers, see there).  Returns the signals: ``attach(node)`` one node to be woken,
    stop the main loop when ``requested``, and call :func:`end_process` last."""
    from rclpy.signals import SignalHandlerOptions

    signals = ShutdownSignals()
    own = signals.install()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO if own else None)
    return signals


def end_process(signals: ShutdownSignals) -> None:
    """After the nodes are finished and destroyed: stop the wake-up thread, shut the context
    down, and ignore further signals - the interpreter's finalization puts the default handlers
    back, and a signal there would kill the process with -2 after a clean shutdown."""
    signals.uninstall()
    if rclpy.ok():
        rclpy.shutdown()
    if signals.installed:
        for sig in _SIGNALS:
            signal.signal(sig, signal.SIG_IGN)


def run_node(node_factory: Callable[[List[str]], Any], args: Optional[List[str]] = None) -> int:
    """Standard main(): init, build the node (a StartupError prints one line and exits 2), spin
    until SIGINT / SIGTERM (any number of them, see ShutdownSignals) or until the node sets
    ``exit_reason``, then finish: wait for the subscribers to acknowledge the last messages,
    ``close()`` the node (the recorder finishes its bag), destroy it and shut the context down,
    in that order.  A requested shutdown exits 0 (or the node's ``exit_code``)."""
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    signals = init_process(args)
    node = None
    executor = None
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
        _wait_for_outputs(node, signals)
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
            if not flush_publishers(node):
                log_warn(
                    node,
                    f'not every subscriber acknowledged the last messages within '
                    f'{FLUSH_BUDGET_S:g} s: a recorder may miss the last of them',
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
