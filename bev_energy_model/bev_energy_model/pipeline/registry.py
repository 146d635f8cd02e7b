"""registry: the table of the project's nodes, written once.

Every place that lists nodes reads it: the commands (``bev run`` / ``bev replay``: which nodes
they create, the ``-p NODE:...`` names they accept, what they record), the builders (classes,
spawn and executor order), ``scripts/gen_config.py`` (one documented ``config/<executable>.yaml``
per node), ``setup.py`` (the console scripts ``ros2 run`` finds) and the tests.

Pure Python, standard library only and nothing of this package at import time: ``setup.py`` loads
this file by its path (no rclpy, no package ``__init__`` needed).  :func:`load_module`,
:func:`node_class` and :func:`params` import a node module when they are called (that needs rclpy).

Roles: a ``source`` publishes the samples (a player, added to the executor last, once every
consumer is matched), a ``stage`` computes from them (model, pack simulator, EKF: on the executor
in table order), a ``sink`` records (polled by the run loop, not on the executor).  The table order
is the order of the ``-p`` node lists in messages and help, of the recorded topics and of spawning.
"""

from dataclasses import dataclass
from typing import List, Tuple

PACKAGE = 'bev_energy_model'


@dataclass(frozen=True)
class NodeSpec:
    """One node: default name (also the NODE of ``-p NODE:PARAM:=VALUE``), executable (console
    script and module ``bev_energy_model.nodes.<executable>``), class, what it does (the title of
    its config file), role, whether ``bev run`` / ``bev replay`` create it, the data topics it
    publishes (``name:pkg/msg/Type``: per sample; the model's calibration per window), its
    latched status topic, and the command option that creates it (``option``: ``route`` = only
    with ``--route ROUTE.csv``; '' = always)."""

    name: str
    executable: str
    cls: str
    title: str
    role: str  # 'source' | 'stage' | 'sink'
    run: bool
    replay: bool
    outputs: Tuple[str, ...] = ()
    status: str = ''
    option: str = ''

    @property
    def module(self) -> str:
        return f'{PACKAGE}.nodes.{self.executable}'

    @property
    def config_file(self) -> str:
        return f'{self.executable}.yaml'


_STATUS_TYPE = 'bev_msgs/msg/CycleStatus'
_BATTERY = 'sensor_msgs/msg/BatteryState'

NODES: Tuple[NodeSpec, ...] = (
    NodeSpec(
        'cycle_player',
        'cycle_player_node',
        'CyclePlayerNode',
        'publishes a drive cycle as DriveSample',
        'source',
        run=True,
        replay=False,
        outputs=('drive_sample:bev_msgs/msg/DriveSample',),
        status=f'cycle_player/status:{_STATUS_TYPE}',
    ),
    NodeSpec(
        'bag_player',
        'bag_player_node',
        'BagPlayerNode',
        'plays an MCAP bag back',
        'source',
        run=False,
        replay=True,
        status=f'bag_player/status:{_STATUS_TYPE}',
    ),
    NodeSpec(
        'energy_model',
        'model_node',
        'ModelNode',
        'the backward energy model online',
        'stage',
        run=True,
        replay=True,
        outputs=(
            'powertrain_state:bev_msgs/msg/PowertrainState',
            f'model/battery_state:{_BATTERY}',
            'energy_totals:bev_msgs/msg/EnergyTotals',
            # per closed calibration window, and the open loop beside the calibrated chain (see
            # model_node: not published with calibration estimate / off; model_outputs())
            'model_calibration:bev_msgs/msg/ModelCalibration',
            f'model/open_loop/battery_state:{_BATTERY}',
        ),
    ),
    NodeSpec(
        'pack_sim',
        'pack_sim_node',
        'PackSimNode',
        'the truth pack and its sensors',
        'stage',
        run=True,
        replay=False,  # a replay plays the recorded (or real) pack instead
        outputs=(f'pack/battery_state:{_BATTERY}', 'pack/truth:bev_msgs/msg/PackTruth'),
    ),
    NodeSpec(
        'soc_ekf',
        'ekf_node',
        'EkfNode',
        'SOC EKF and remaining range',
        'stage',
        run=True,
        replay=True,
        outputs=(
            'soc_estimate:bev_msgs/msg/SocEstimate',
            'range_estimate:bev_msgs/msg/RangeEstimate',
            f'ekf/battery_state:{_BATTERY}',
        ),
    ),
    NodeSpec(
        'arrival',
        'arrival_node',
        'ArrivalNode',
        'arrival estimate along a route plan',
        'stage',
        run=True,
        replay=True,
        # the plan it publishes latched from its route_file, and its estimates
        outputs=(
            'route_plan:bev_msgs/msg/RoutePlan',
            'arrival_estimate:bev_msgs/msg/ArrivalEstimate',
        ),
        option='route',  # bev run / bev replay --route ROUTE.csv
    ),
    NodeSpec(
        'recorder',
        'recorder_node',
        'RecorderNode',
        'records topics to an MCAP bag',
        'sink',
        run=True,
        replay=True,
    ),
)

_BY_NAME = {n.name: n for n in NODES}

#: the nodes ``bev run`` can create (those with an ``option`` only when it is given)
RUN_NODES: Tuple[str, ...] = tuple(n.name for n in NODES if n.run)
#: the nodes ``bev replay`` can create (likewise)
REPLAY_NODES: Tuple[str, ...] = tuple(n.name for n in NODES if n.replay)
#: the stages a replay runs again (their recorded parameters are reused, their outputs computed)
#: without options (the arrival node's, with --route, see :func:`replay_outputs`)
REPLAYED_STAGES: Tuple[str, ...] = tuple(
    n.name for n in NODES if n.replay and n.role == 'stage' and not n.option
)
#: what ``bev run`` (``ros2 run bev_energy_model pipeline``, the launch file) records without
#: options (``name:type``: the recorder subscribes without waiting for discovery)
RECORDED: Tuple[str, ...] = tuple(
    t
    for n in NODES
    if n.run and not n.option
    for t in n.outputs + ((n.status,) if n.status else ())
)
#: /clock, published by a player with ``publish_clock``
CLOCK_TOPIC = '/clock'
#: topics a replay computes anew or makes itself, never played from the input bag
REPLAY_OUTPUTS: Tuple[str, ...] = (
    tuple('/' + t.split(':')[0] for s in REPLAYED_STAGES for t in _BY_NAME[s].outputs)
    + tuple('/' + n.status.split(':')[0] for n in NODES if n.status)
    + (CLOCK_TOPIC,)
)


def option_nodes(options: Tuple[str, ...] = ()) -> Tuple[str, ...]:
    """The nodes of the given command options (``('route',)``: the arrival node)."""
    return tuple(n.name for n in NODES if n.option and n.option in options)


def replay_outputs(options: Tuple[str, ...] = ()) -> Tuple[str, ...]:
    """REPLAY_OUTPUTS plus the topics of the option nodes created (``--route``: the recorded
    route_plan and arrival_estimate are replaced by the new ones; without it they are played as
    recorded, like any other input topic)."""
    return REPLAY_OUTPUTS + tuple(
        '/' + t.split(':')[0] for s in option_nodes(options) for t in _BY_NAME[s].outputs
    )


#: where the measured pack can be in an input bag: the pack simulator's (``bev run``) or
#: ``bev import-tum``'s topic (bag/tum_import.py); the EKF listens on the first
MEASUREMENT_TOPICS: Tuple[str, ...] = ('/pack/battery_state', '/battery/state')

#: console scripts beside the nodes' own: the chain in one process, and the CLI
EXTRA_SCRIPTS: Tuple[Tuple[str, str], ...] = (
    ('pipeline', f'{PACKAGE}.pipeline.builders:main'),
    ('bev', f'{PACKAGE}.cli:main'),
)


def node(name: str) -> NodeSpec:
    """The spec of a node by its default name (KeyError for an unknown one)."""
    return _BY_NAME[name]


def outputs_of(name: str) -> Tuple[str, ...]:
    """Names (without type, without the leading '/') of the per-sample topics a node publishes."""
    return tuple(t.split(':')[0] for t in _BY_NAME[name].outputs)


def model_outputs(calibration: str) -> Tuple[str, ...]:
    """The energy model's outputs (``name:type``) with its ``calibration`` parameter at that
    value (model_node: ``estimate`` publishes no open loop beside the outputs, ``off`` no
    calibration either)."""
    drop = {
        'apply': (),
        'estimate': ('model/open_loop/battery_state',),
        'off': ('model/open_loop/battery_state', 'model_calibration'),
    }[calibration]
    return tuple(t for t in _BY_NAME['energy_model'].outputs if t.split(':')[0] not in drop)


def console_scripts() -> List[str]:
    """setup.py's ``console_scripts``: every node's executable, then the extra scripts."""
    return [f'{n.executable} = {n.module}:main' for n in NODES] + [
        f'{name} = {target}' for name, target in EXTRA_SCRIPTS
    ]


def script_names() -> List[str]:
    """The executables ``ros2 run bev_energy_model <name>`` finds."""
    return [n.executable for n in NODES] + [name for name, _ in EXTRA_SCRIPTS]


def load_module(name: str):
    """The node's module (imports rclpy and the messages)."""
    import importlib

    return importlib.import_module(_BY_NAME[name].module)


def node_class(name: str):
    """The node's class."""
    return getattr(load_module(name), _BY_NAME[name].cls)


def params(name: str):
    """The node's parameter specs (``PARAMS`` of its module: nodes.common.Param)."""
    return list(load_module(name).PARAMS)
