"""Shared plumbing of the bev-energy nodes: parameters, QoS, time stamps, safe callbacks.

The nodes are thin wrappers around ``bev_energy_model.core``; everything here is ROS glue.
The process life cycle (signals, ``run_node``, logging at shutdown) is :mod:`.process`.
Parameters that several nodes declare are specified once here (``vehicle_param``,
``soc0_param``, ``qos_depth_param``, ``time_jump_reset_param``, ``max_gap_param``, the
``check_vehicle`` validator); each node passes the description of what the value does in it.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import sys
import traceback
from typing import Any, Callable, Dict, Iterable, List, Optional, Sequence

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterException,
)
from rclpy.node import Node
from rclpy.publisher import Publisher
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


# --- whose message: one pipeline's stages take only its own publishers' messages ---------------


class CountedPublisher(Publisher):
    """A publisher that counts what it sends (``sent``): the DDS writer numbers its samples
    1, 2, 3, ... (rclpy's message info, ``publication_sequence_number``), so a stage of
    the same process can tell this publisher's messages from another process's
    (:class:`SourceCheck`)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.sent = 0

    def publish(self, msg) -> None:
        self.sent += 1  # before: a message can never be numbered above what was counted
        super().publish(msg)


class SourceCheck:
    """A subscription callback ``(msg, info)`` that drops messages which did not come from
    ``pub``, this process's publisher on the topic, and calls ``fn(msg)`` with the others.

    Off (``pub`` None) unless a pipeline wires it (``Pipeline.wire_sources``): a node run on its
    own takes any publisher (a CAN bridge, a bag, ``ros2 topic pub``).  Wired, a message is ours
    when its writer number ``n`` is above the last one taken and at most what ``pub`` has sent
    (in-process, one executor: a message is taken only after its ``publish`` returned).  Another
    process's publisher numbers its own samples from 1: what it sends is either at or below our
    last (a younger stream) or beyond what we sent (an older one); either is counted in
    ``foreign``, logged once and never handed on - the pipeline then stops with the cross-talk
    error.  A forward jump within what we sent is our own message after a loss (``gaps``; for a
    latched topic the expected case: a late subscriber gets only the last one)."""

    __slots__ = ('node', 'fn', 'latched', 'topic', 'pub', 'last', 'foreign', 'gaps')

    def __init__(self, node, fn: Callable, latched: bool = False):
        self.node = node
        self.fn = fn
        self.latched = latched
        self.topic = ''
        self.pub: Optional[CountedPublisher] = None
        self.last = 0
        self.foreign = 0
        self.gaps = 0

    def __call__(self, msg, info):
        pub = self.pub
        if pub is not None:
            n = info.get('publication_sequence_number') if info else None
            if n is not None:
                if n <= self.last or n > pub.sent:
                    self.foreign += 1
                    if self.foreign == 1:
                        self.node.get_logger().error(
                            f'a message on {self.topic} that this pipeline did not publish '
                            f'(writer sample #{n}; ours has sent {pub.sent}, the last taken was '
                            f'#{self.last}): another process publishes there; dropped'
                        )
                    return None
                if n != self.last + 1 and not self.latched:
                    self.gaps += 1
                self.last = n
        return self.fn(msg)


class ChainNode(Node):
    """Base of the suite's nodes: publishers count what they send (:class:`CountedPublisher`)
    and :meth:`subscribe` creates guarded subscriptions a pipeline can restrict to its own
    publishers (:class:`SourceCheck`, in ``source_checks``).  ``counters`` (rejections by
    reason) must exist before :meth:`subscribe` is called."""

    def __init__(self, *args, **kwargs):
        self.source_checks: List[SourceCheck] = []
        # the subscriptions to earlier stages' data (not feedback from later ones, not latched
        # plans): what ``stop_after_upstream_s`` waits on at a stop (process.run_node)
        self.upstream_subscriptions: list = []
        super().__init__(*args, **kwargs)

    def create_publisher(self, *args, **kwargs):
        kwargs.setdefault('publisher_class', CountedPublisher)
        return super().create_publisher(*args, **kwargs)

    def subscribe(
        self, msg_type, topic: str, fn: Callable, qos, latched: bool = False, upstream: bool = True
    ):
        """``create_subscription`` with ``fn`` guarded (:func:`guarded`) behind a
        :class:`SourceCheck`.  ``upstream``: the data of an earlier stage (False: feedback from
        a later one, e.g. the model's pack measurements, the player's acknowledgements)."""
        check = SourceCheck(self, guarded(self, self.counters, fn), latched)
        sub = self.create_subscription(msg_type, topic, check, qos)
        check.topic = sub.topic_name
        self.source_checks.append(check)
        if upstream and not latched:
            self.upstream_subscriptions.append(sub)
        return sub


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


#: the stop of a stage after its upstream (process.run_node); in START_PARAMS and the recorder's
UPSTREAM_PARAM = Param(
    'stop_after_upstream_s',
    0.0,
    'at a stop (SIGINT / SIGTERM), go on taking input for at most this long, until no earlier '
    'stage publishes to this one any more: what they send while they finish still reaches it '
    '(a Ctrl-C stops every process at once); SIGTERM or Ctrl-C again ends it; 0 = stop at once',
    's',
    lo=0.0,
    hi=60.0,
    read_only=True,
)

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
    UPSTREAM_PARAM,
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
