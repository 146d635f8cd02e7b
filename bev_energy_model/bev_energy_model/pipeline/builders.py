"""builders: the in-process chains of ``bev run`` and ``bev replay``, and the ``pipeline``
executable.

:func:`build_pipeline`: cycle player -> energy model -> pack simulator -> EKF (+ recorder).
:func:`build_replay`: bag player (inputs of a recorded drive) -> energy model -> EKF + recorder.
Either with ``route`` (``--route ROUTE.csv``): + the arrival node, which publishes the plan latched
on ``route_plan`` and its ``arrival_estimate`` at 1 Hz of drive time (both recorded); it gets the
energy model's vehicle and mass, and the drive starts once it holds the plan.
Both go through one node-spawning loop (every override must name a declared parameter) and one
discovery wait (the source joins the executor once every consumer is matched, so no stage misses
the first samples).  Overrides come per node, as ``overrides.resolve_overrides`` returns them:
the commands resolve the user's ``-p`` once and pass the result; the builders add their own
defaults only where nothing was given.

``ros2 run bev_energy_model pipeline`` / ``python -m bev_energy_model.pipeline`` take the usual
``--ros-args -p name:=value`` (applied to every node that declares the parameter, as a launch
file's global parameters would be), or per node ``-p node:param:=value`` through ``bev run``.

One SingleThreadedExecutor: rclpy 7.1's (Jazzy) MultiThreadedExecutor was measured here two
orders of magnitude slower on this chain and stalled its flow control and its latched status
(every callback holds the GIL anyway; see ros2/rclpy#1452), so it is not offered.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
import sys
import time
from typing import Any, Dict, List, Optional, Sequence, Union

from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from bev_energy_model.errors import StartupError
from bev_energy_model.pipeline import registry
from bev_energy_model.pipeline.overrides import Overrides, parse_overrides, resolve_overrides
from bev_energy_model.pipeline.runner import Monitor, Pipeline, execute

#: how long the stages may take to discover each other [s]
DISCOVERY_TIMEOUT_S = 10.0


# --- which nodes ------------------------------------------------------------------------------
def pipeline_nodes(
    with_pack: bool = True, with_ekf: bool = True, record: bool = False, route: bool = False
) -> List[str]:
    """The nodes :func:`build_pipeline` creates, in registry order (the EKF observes the
    simulated pack: no pack, no EKF; the arrival node only with a route and the EKF)."""
    off = set() if route and with_pack and with_ekf else set(registry.option_nodes(('route',)))
    if not with_pack:
        off |= {'pack_sim', 'soc_ekf'}
    if not with_ekf:
        off.add('soc_ekf')
    if not record:
        off.add('recorder')
    return [n for n in registry.RUN_NODES if n not in off]


def replay_nodes(with_ekf: bool, route: bool = False) -> List[str]:
    """The nodes :func:`build_replay` creates (the EKF only when the bag has measurements, the
    arrival node only with a route)."""
    off = set() if route else set(registry.option_nodes(('route',)))
    return [n for n in registry.REPLAY_NODES if (with_ekf or n != 'soc_ekf') and n not in off]


def _route_overrides(overrides, route: str) -> None:
    """The arrival node's defaults: the route file, and the energy model's vehicle, mass and
    road-load coefficients (the calibration's factors are relative to them; -p arrival:...
    overrides)."""
    arr = overrides.setdefault('arrival', {})
    arr.setdefault('route_file', str(route))
    model = overrides.get('energy_model', {})
    for k in ('vehicle', 'mass_kg', 'c_rr', 'c_d'):
        if k in model:
            arr.setdefault(k, model[k])


def _route_recorded() -> List[str]:
    """What the recorder records of the arrival node: its estimates (typed: subscribed at
    once) and the plan by name only, so that the recorder subscribes with the publisher's QoS
    (transient-local: the plan, published once at start-up, is in its history)."""
    return [
        t if not t.startswith('route_plan:') else 'route_plan'
        for t in registry.node('arrival').outputs
    ]


def _route_ready(nodes, executor, timeout_s: float = DISCOVERY_TIMEOUT_S) -> None:
    """Spin until the arrival node holds its plan and its inputs are matched."""
    node = nodes.get('arrival')
    if node is None:
        return
    deadline = time.monotonic() + timeout_s
    while not node.ready():
        if time.monotonic() > deadline:
            raise StartupError(
                f'arrival: no route plan held or inputs not matched within {timeout_s:g} s'
            )
        executor.spin_once(timeout_sec=0.01)


def _model_mode(overrides) -> str:
    """The energy model's ``calibration`` setting in these overrides (else its default)."""
    from bev_energy_model.pipeline.overrides import declared_defaults

    mode = overrides.get('energy_model', {}).get('calibration')
    return mode if mode is not None else declared_defaults('energy_model')['calibration']


def _not_published(mode: str):
    """The energy model's topics (``name:type``) it does not publish in calibration ``mode``."""
    every = registry.node('energy_model').outputs
    return set(every) - set(registry.model_outputs(mode))


# --- the input of a replay --------------------------------------------------------------------
@dataclass
class ReplaySource:
    """An input bag opened once for a replay, with what the command and the builder read from
    it: topic names (recorded names are fully qualified in rosbag2 bags; relative ones are
    accepted too), the measurement topic, the BMS SoC a real trip starts at.  The bag player
    takes the reader over (and closes it)."""

    reader: Any  # bag.reader.BagReader
    names: Dict[str, str]  # fully qualified name -> recorded name
    measurement: Optional[str]
    soc_ref: Optional[float]
    #: recorded names not to play, and why (a definition that is not ours, a name our nodes
    #: use with another type)
    unplayable: Dict[str, str] = field(default_factory=dict)

    @classmethod
    def open(cls, bag) -> ReplaySource:
        """Open and check ``bag`` (bag.verify: the topics the model and the EKF consume have
        their type, our definition, and decodable messages); a bag that cannot be read, has no
        drive samples or fails a check is a StartupError (one line)."""
        from bev_energy_model.bag.reader import BagError, BagReader

        try:
            reader = BagReader(bag)
        except BagError as exc:
            raise StartupError(str(exc)) from None
        try:
            names = {'/' + name.lstrip('/'): name for name in reader.topics}
            if '/drive_sample' not in names:
                raise StartupError(
                    f'{bag}: no /drive_sample topic to replay (has {", ".join(sorted(names))})'
                )
            meas = next((t for t in registry.MEASUREMENT_TOPICS if t in names), None)
            unplayable = _check_input(reader, names, meas)
            soc_ref = None
            if '/reference/bms_soc' in names:  # a real trip: the model starts at the BMS SoC
                ref = [names['/reference/bms_soc']]
                for m in reader.messages(topics=ref, deserialize=True):
                    if math.isfinite(m.msg.percentage):
                        soc_ref = float(m.msg.percentage)
                        break
        except BaseException:
            reader.close()
            raise
        return cls(reader, names, meas, soc_ref, unplayable)

    @property
    def path(self) -> str:
        return str(self.reader.path)

    @property
    def with_ekf(self) -> bool:
        return self.measurement is not None

    def topic(self, full: str):
        """TopicInfo of a fully qualified topic name."""
        return self.reader.topics[self.names[full]]

    def close(self) -> None:
        self.reader.close()


# --- the input of a run ----------------------------------------------------------------------
def check_cycle_for_chain(player: Node, model: Node) -> None:
    """The cycle as the player plays it (loaded, resampled and repeated by the player node, which
    checked the file's rows with the default limits and the size) against the model node's
    effective input limits (``max_speed_mps`` / ``max_grade_rad`` / ``max_accel_mps2``,
    core.inputs) and ``max_gap_s``, before the source starts: a sample the model would reject
    (a window of them would stall the flow control) or a step it would not integrate is a
    StartupError naming it and the parameter."""
    from bev_energy_model.core.inputs import InputError, check_arrays

    cyc = player.cycle
    mp = model.params
    limits = model.stage.limits()  # core.chain.ModelStage: the limits its samples are held to
    try:
        check_arrays(limits, cyc.time_s, cyc.speed_mps, cyc.grade_rad, cyc.aux_power_w)
    except InputError as exc:
        k = exc.index
        param = {
            'speed_too_high': 'max_speed_mps',
            'grade_too_large': 'max_grade_rad',
            'accel_too_large': 'max_accel_mps2',
        }.get(exc.reason)
        raise StartupError(
            f'cycle {cyc.name}: sample {k} (t = {cyc.time_s[k] - cyc.time_s[0]:.6g} s): '
            f'{exc.detail}'
            + (f' (energy_model:{param} = {mp[param]:g})' if param else '')
            + ': the model would reject it'
        ) from None
    gap = mp['max_gap_s']
    if len(cyc) > 1:
        dt = cyc.time_s[1:] - cyc.time_s[:-1]
        k = int(dt.argmax())
        if dt[k] > gap:
            raise StartupError(
                f'cycle {cyc.name}: a step of {dt[k]:.6g} s after t = '
                f'{cyc.time_s[k] - cyc.time_s[0]:.6g} s is longer than energy_model:max_gap_s '
                f'({gap:g} s): the model would restart its time base there instead of '
                'integrating the step; resample the cycle (rate_hz) or raise max_gap_s'
            )


#: names our replay nodes use with a type of their own (besides the consumed inputs, checked by
#: bag.verify, and the outputs, which are never played)
_FIXED_TYPES = {
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    '/rosout': 'rcl_interfaces/msg/Log',
    '/parameter_events': 'rcl_interfaces/msg/ParameterEvent',
}


def _check_input(reader, names: Dict[str, str], meas: Optional[str]) -> Dict[str, str]:
    """The consumed topics must be right (StartupError otherwise); returns the other recorded
    topics that must not be played: known types whose recorded definition is not ours (their
    bytes would be re-recorded under our definition) and names our nodes use with another type."""
    from bev_energy_model.bag import schema
    from bev_energy_model.bag.reader import BagError
    from bev_energy_model.bag.verify import definition_matches, verify_topic

    consumed = {'/drive_sample': ('bev_msgs/msg/DriveSample', 'the energy model')}
    if meas is not None:
        consumed[meas] = ('sensor_msgs/msg/BatteryState', 'the EKF')
    for full, (typ, who) in consumed.items():
        try:
            verify_topic(reader, names[full], typ, who)
        except BagError as exc:
            raise StartupError(str(exc)) from None
    skip: Dict[str, str] = {}
    for full, name in names.items():
        if full in consumed or full in registry.REPLAY_OUTPUTS:
            continue
        info = reader.topics[name]
        fixed = _FIXED_TYPES.get(full)
        if fixed is not None and info.type != fixed:
            skip[name] = f'type {info.type}, but our nodes use {full} as {fixed}'
            continue
        try:
            schema.message_class(info.type)
        except schema.SchemaError:
            continue  # not installed: the player skips it with its own warning
        why = definition_matches(info, info.type)
        if why is not None:
            skip[name] = f'{info.type}: {why}'
    return skip


# --- the builders -----------------------------------------------------------------------------
def build_pipeline(
    overrides: Optional[Overrides] = None,
    with_pack: bool = True,
    with_ekf: bool = True,
    context=None,
    record: Optional[str] = None,
    record_overwrite: bool = False,
    route: Optional[str] = None,
) -> Pipeline:
    """Create the nodes (player in max_speed mode unless overridden) on one executor.
    ``overrides``: {node: {param: value}} (resolved; not modified); ``route``: a plan CSV for
    the arrival node."""
    with_ekf = with_ekf and with_pack  # the EKF observes the simulated pack
    if route and not with_ekf:
        raise StartupError('a route needs the EKF (the arrival estimate starts from its SOC)')
    names = pipeline_nodes(with_pack, with_ekf, bool(record), bool(route))
    overrides = {k: dict(v) for k, v in (overrides or {}).items()}
    player = overrides.setdefault('cycle_player', {})
    player.setdefault('max_speed', True)
    # flow control: the last stage acknowledges (EKF estimate, else pack truth, else the model)
    last = (
        ('soc_estimate', 'soc_estimate')
        if with_ekf
        else ('pack/truth', 'pack_truth')
        if with_pack
        else ('powertrain_state', 'powertrain_state')
    )
    player.setdefault('flow_control_topic', last[0])
    player.setdefault('flow_control_type', last[1])
    # the simulated pack is driven by the model's own power: the calibration is estimated and
    # published, the outputs stay open loop (applying it would feed it back into the pack);
    # without a pack there is nothing to calibrate from
    model = overrides.setdefault('energy_model', {})
    model.setdefault('calibration', 'estimate' if with_pack else 'off')
    # pack_sim answers each model step with the pack over that step: a step mean, not a sample
    model.setdefault('measurement_is_step_mean', True)
    mode = _model_mode(overrides)
    # the player starts once the model listens (the monitor is matched before the player is added)
    player.setdefault('wait_for_subscribers', 1)
    if route:
        _route_overrides(overrides, route)
    if record:
        rec = overrides.setdefault('recorder', {})
        rec.setdefault('output', str(record))
        rec.setdefault('overwrite', record_overwrite)
        # faster (or slower) than real time: the bag's log time is the drive's own time
        real_time = not player.get('max_speed') and player.get('speed_factor', 1.0) == 1.0
        rec.setdefault('log_time', 'receive' if real_time else 'header')
        silent = _not_published(_model_mode(overrides))
        topics = [t for t in registry.RECORDED if t not in silent]
        if route:
            topics += _route_recorded()
        rec.setdefault('topics', ','.join(topics))
        # the player starts once the model and the recorder listen to drive_sample
        player['wait_for_subscribers'] = max(player.get('wait_for_subscribers', 1), 2)
    if route:  # ... and the arrival node
        player['wait_for_subscribers'] = player.get('wait_for_subscribers', 1) + 1
    # powertrain_state feeds the monitor and the pack simulator (or, without it, the player's
    # flow control), and the EKF (model-current fallback); pack/battery_state feeds the EKF
    subscribers = {'powertrain_state': 2 + (1 if with_ekf else 0)}
    if with_ekf:
        subscribers['pack/battery_state'] = 1 + (mode != 'off')
    return _assemble(
        'pipeline',
        names,
        overrides,
        context,
        publishers=['powertrain_state', 'energy_totals']
        + (['pack/truth'] if with_pack else [])
        + (['soc_estimate'] if with_ekf else [])
        + (['model_calibration'] if with_ekf and _model_mode(overrides) != 'off' else []),
        subscribers=subscribers,
        with_pack=with_pack,
        with_ekf=with_ekf,
    )


def build_replay(
    bag: Union[str, ReplaySource],
    out: str,
    overrides: Optional[Overrides] = None,
    rate: Optional[float] = None,
    overwrite: bool = False,
    context=None,
    route: Optional[str] = None,
) -> Pipeline:
    """Re-run the model and the EKF over a recorded drive: a bag player plays the inputs
    (drive samples, the measured pack, and every other recorded topic but the ones computed
    here), and the recorder writes inputs and new outputs into ``out``.  As fast as the EKF
    keeps up (flow control on the measurements), or at ``rate`` x the recorded time.
    ``bag``: a path, or the :class:`ReplaySource` the command opened (then read no more);
    ``overrides``: {node: {param: value}} (resolved; not modified); ``route``: a plan CSV for
    the arrival node (the recorded route_plan and arrival_estimate are then not played)."""
    source = bag if isinstance(bag, ReplaySource) else ReplaySource.open(bag)
    try:
        return _build_replay(source, out, overrides, rate, overwrite, context, route)
    except BaseException:
        source.close()
        raise


def _build_replay(
    source: ReplaySource, out, overrides, rate, overwrite, context, route=None
) -> Pipeline:
    raw = source.names
    with_ekf = source.with_ekf
    if route and not with_ekf:
        raise StartupError(
            f'{source.path}: --route needs the measured pack (the arrival estimate starts from '
            "the EKF's SOC), and the bag has none"
        )
    options = ('route',) if route else ()
    overrides = {k: dict(v) for k, v in (overrides or {}).items()}
    player = overrides.setdefault('bag_player', {})
    player.setdefault('bag', source.path)
    player.setdefault(
        'exclude_topics',
        ','.join(
            [raw[t] for t in registry.replay_outputs(options) if t in raw]
            + list(source.unplayable)
        ),
    )
    if source.measurement == '/battery/state':
        player.setdefault('remap', f'{raw["/battery/state"]}:=/pack/battery_state')
    if source.soc_ref is not None:
        overrides.setdefault('energy_model', {}).setdefault('soc0', round(source.soc_ref, 6))
    if rate is None:
        player.setdefault('max_speed', True)
        src = (
            ('/pack/battery_state', 'soc_estimate', 'soc_estimate')
            if with_ekf
            else ('/drive_sample', 'powertrain_state', 'powertrain_state')
        )
        player.setdefault('flow_control_source', src[0])
        player.setdefault('flow_control_topic', src[1])
        player.setdefault('flow_control_type', src[2])
    else:
        player.setdefault('max_speed', False)
        player.setdefault('rate', float(rate))
    # the model (or EKF) and the recorder (and the arrival node on drive_sample)
    player.setdefault('wait_for_subscribers', 3 if route else 2)
    if route:
        _route_overrides(overrides, route)
        if '/reference/bms_soc' in raw:  # a real trip: arrival SOC on the BMS's basis
            overrides['arrival'].setdefault('bms_soc_topic', raw['/reference/bms_soc'])
    rec = overrides.setdefault('recorder', {})
    rec.setdefault('output', str(out))
    rec.setdefault('overwrite', overwrite)
    # not at the recorded pace: the bag's log time is the drive's own time (its header stamps)
    rec.setdefault('log_time', 'receive' if rate == 1.0 else 'header')
    # record what is played (after remapping) and the outputs of the stages that run again
    remap = dict(i.split(':=') for i in player.get('remap', '').split(',') if ':=' in i)
    excl = set(player['exclude_topics'].split(','))
    played = [
        f'/{remap.get(name, full).lstrip("/")}:{source.topic(full).type}'
        for full, name in raw.items()
        if name not in excl
    ]
    stages = [n for n in registry.REPLAYED_STAGES if with_ekf or n != 'soc_ekf']
    silent = _not_published(_model_mode(overrides))
    outputs = [t for n in stages for t in registry.node(n).outputs if t not in silent]
    if route:
        outputs += _route_recorded()
    rec.setdefault('topics', ','.join(played + outputs))
    calibrating = with_ekf and _model_mode(overrides) != 'off'
    return _assemble(
        'replay',
        replay_nodes(with_ekf, bool(route)),
        overrides,
        context,
        publishers=['powertrain_state']
        + (['soc_estimate'] if with_ekf else [])
        + (['model_calibration'] if calibrating else []),
        subscribers={},
        extra={'bag_player': {'reader': source.reader}},
        with_pack=False,
        with_ekf=with_ekf,
        replay=True,
    )


# --- shared by both ---------------------------------------------------------------------------
def _assemble(
    label: str,
    names: Sequence[str],
    overrides: Overrides,
    context,
    publishers: Sequence[str],
    subscribers: Dict[str, int],
    extra: Optional[Dict[str, Dict[str, Any]]] = None,
    **pipeline_kw,
) -> Pipeline:
    """Spawn ``names``, put the monitor and the stages on one executor, wait until they have
    discovered each other, then add the source (the recorder is not on the executor:
    ``Pipeline.run_until_done`` polls it, RecorderNode.drain)."""
    kw = {'context': context} if context is not None else {}
    created = time.monotonic()
    nodes = _spawn(names, overrides, kw, extra or {})
    specs = [registry.node(n) for n in names]
    source = next(s for s in specs if s.role == 'source')
    monitor = executor = None
    try:
        if source.name == 'cycle_player':
            check_cycle_for_chain(nodes['cycle_player'], nodes['energy_model'])
        monitor = Monitor(status_topic=source.status.split(':')[0], **kw)
        executor = SingleThreadedExecutor(**kw)
        pipe = Pipeline(nodes, monitor, executor, **pipeline_kw)
        pipe.wire_sources()  # before anything spins: only our publishers' messages are taken
        # another pipeline on this domain would feed ours (and ours it): refuse before any of
        # our nodes spins - nothing of ours answers a foreign message or feeds the other one
        # (runner.py, cross-talk)
        pipe.check_foreign_at_start(since=created)
        executor.add_node(monitor)
        for s in specs:
            if s.role == 'stage':
                executor.add_node(nodes[s.name])
        _wait_for_graph(label, monitor, executor, publishers, subscribers)
        _route_ready(nodes, executor)
        executor.add_node(nodes[source.name])
    except BaseException:
        _destroy(list(nodes.values()) + ([monitor] if monitor is not None else []))
        if executor is not None:
            executor.shutdown()
        raise
    return pipe


def _spawn(
    names: Sequence[str], overrides: Overrides, kw: Dict[str, Any], extra: Dict[str, Dict]
) -> Dict[str, Node]:
    """Create the nodes in order with their overrides; an override for a node not created here
    or for a parameter the node does not declare is an error, never silently ignored."""
    stray = [n for n in overrides if n not in names]
    if stray:
        raise StartupError(f'no node {stray[0]!r} here (nodes: {", ".join(names)})')
    from rclpy._rclpy_pybind11 import RCLError

    nodes: Dict[str, Node] = {}
    try:
        for name in names:
            given = overrides.get(name, {})
            try:
                node = registry.node_class(name)(
                    name,
                    parameter_overrides=[Parameter(k, value=v) for k, v in given.items()],
                    allow_undeclared_parameters=False,
                    automatically_declare_parameters_from_overrides=False,
                    **kw,
                    **extra.get(name, {}),
                )
            except RCLError as exc:  # e.g. one topic with two types (a -p naming the wrong one)
                text = str(exc).split(', at ')[0]
                raise StartupError(f'node {name}: {text}') from None
            nodes[name] = node
            unknown = [p for p in given if not node.has_parameter(p)]
            if unknown:
                raise StartupError(f'node {name} has no parameter {", ".join(unknown)}')
    except BaseException:
        _destroy(list(nodes.values()))
        raise
    return nodes


def _destroy(nodes: List[Node]) -> None:
    for n in reversed(nodes):
        n.destroy_node()


def _wait_for_graph(
    label: str,
    monitor: Node,
    executor,
    publishers: Sequence[str],
    subscribers: Dict[str, int],
    timeout_s: float = DISCOVERY_TIMEOUT_S,
) -> None:
    """Spin until every topic of ``publishers`` has a publisher and every topic of
    ``subscribers`` that many subscriptions (as the monitor sees the graph)."""
    deadline = time.monotonic() + timeout_s
    while not all(monitor.count_publishers(t) >= 1 for t in publishers):
        if time.monotonic() > deadline:
            raise StartupError(
                f'{label}: the stages did not discover each other within {timeout_s:g} s '
                f'({list(publishers)})'
            )
        executor.spin_once(timeout_sec=0.01)
    for topic, n in subscribers.items():
        while monitor.count_subscribers(topic) < n:
            if time.monotonic() > deadline:
                raise StartupError(
                    f'{label}: the consumers of {topic} did not subscribe within {timeout_s:g} s'
                )
            executor.spin_once(timeout_sec=0.01)


# --- the `pipeline` executable ----------------------------------------------------------------
def ros_param_items(argv: List[str]) -> List[str]:
    """The ``NAME:=VALUE`` (or ``NODE:NAME:=VALUE``) items of ``-p``/``--param`` inside the
    ``--ros-args`` sections of a command line."""
    items: List[str] = []
    inside = False
    it = iter(argv)
    for a in it:
        if a == '--ros-args':
            inside = True
        elif a == '--':
            inside = False
        elif inside and a in ('-p', '--param'):
            item = next(it, None)
            if item is not None:
                items.append(item)
    return items


USAGE = """usage: ros2 run bev_energy_model pipeline [-h] [--ros-args -p NAME:=VALUE ...]

The whole chain in one process (cycle player -> energy model -> pack simulator -> EKF) with the
nodes' defaults, the player as fast as the consumers keep up; ends by itself after the last
sample and prints the summary as `key: value` lines. A `-p NAME:=VALUE` after --ros-args goes to
every node that declares NAME. For per-node parameters, recording and named scenarios use
`bev run` (bev run --help).

options:
  -h, --help  show this help and exit
"""


def main(args: Optional[List[str]] = None) -> int:
    """``ros2 run bev_energy_model pipeline [--ros-args -p name:=value ...]``: the demo chain
    with the nodes' defaults (player at max speed), summary printed as ``key: value`` lines.
    ``-h``/``--help`` prints the usage; any other argument outside ``--ros-args`` is an error
    (exit 2), never silently ignored."""
    from rclpy.utilities import remove_ros_args

    argv = list(args if args is not None else sys.argv)
    own = remove_ros_args(args=argv)[1:]
    if any(a in ('-h', '--help') for a in own):
        print(USAGE, end='')
        return 0
    if own:
        print(f'pipeline: error: unrecognized arguments: {" ".join(own)}', file=sys.stderr)
        print(USAGE.splitlines()[0], file=sys.stderr)
        return 2
    # --ros-args -p values beat the builder's own defaults (max_speed, flow control, ...): rclpy
    # would let the overrides the builder passes win over the global ones
    try:
        given = parse_overrides(ros_param_items(argv))
        resolved = resolve_overrides(given, pipeline_nodes(True, True, False))
    except StartupError as exc:
        print(f'pipeline: error: {exc}', file=sys.stderr)
        return 2
    code, ok, s = execute(lambda: build_pipeline(resolved), args=argv)
    for k, v in s.items():
        print(f'{k}: {v:.6g}' if isinstance(v, float) else f'{k}: {v}')
    return code if code else (0 if ok else 1)


if __name__ == '__main__':
    raise SystemExit(main())
