"""Test-wide set-up: DDS isolation, paths, an rclpy context per test and the node test rig.

``make test`` (scripts/run_tests.sh) already exports a per-run ROS_DOMAIN_ID and
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; the defaults below cover a bare ``pytest`` run in a
shell that sourced env.sh.  They must be set before rclpy initialises a context.
"""

import math
import os
from pathlib import Path
import random
import signal

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
# A test run started as a background job of a non-interactive shell (`make test &`, a CI runner
# that detaches) inherits SIGINT *ignored*, and so does every process a test starts: a Python
# child then installs no KeyboardInterrupt handler, and the Ctrl-C tests (bev fleet, bev run,
# ros2 launch, the recorder) measured the ignored signal instead of a user's Ctrl-C (4 of them
# failed that way on a clean clone here).  A handler here makes the children start with the
# default disposition, as from a terminal.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
os.environ.setdefault('ROS_DOMAIN_ID', str(random.Random(os.getpid()).randint(101, 200)))

import pytest  # noqa: E402
from waiting import spin_until  # noqa: E402 - the one spin-until helper (tests/waiting.py)

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = (REPO.parent / 'shared' / 'data').resolve()


@pytest.fixture(scope='session')
def repo_root() -> Path:
    return REPO


@pytest.fixture
def ros_context():
    """A fresh rclpy context for one test, shut down after it (rclpy imported only here, so
    the core tests run without ROS)."""
    rclpy = pytest.importorskip(
        'rclpy', reason='rclpy not importable: run the tests through `make test`'
    )
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        if ctx.ok():
            rclpy.shutdown(context=ctx)


@pytest.fixture(scope='session')
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(
            f'shared reference data not found at {SHARED_DATA} (expected ../shared/data '
            'beside the repository)'
        )
    return SHARED_DATA


# Fields that sensor_msgs/BatteryState defines as NaN = "not measured"; our nodes document which
# ones they leave unmeasured (module docstrings of model_node / pack_sim_node / ekf_node).
NAN_ALLOWED = {
    'model': {'temperature'},
    'model_open_loop': {'temperature'},
    'ekf': {'temperature'},
    'pack': {'temperature', 'charge', 'capacity', 'percentage'},
}


def non_finite_fields(msg, path=''):
    """Names of the float fields (recursively, arrays included) of ``msg`` that are not finite."""
    bad = []
    allowed = (
        NAN_ALLOWED.get(getattr(msg, 'location', None), set())
        if type(msg).__name__ == 'BatteryState'
        else set()
    )
    for name in msg.get_fields_and_field_types():
        v = getattr(msg, name)
        where = f'{path}{name}'
        if isinstance(v, float):
            if not math.isfinite(v) and name not in allowed:
                bad.append(where)
        elif hasattr(v, 'get_fields_and_field_types'):
            bad += non_finite_fields(v, where + '.')
        elif isinstance(v, (list, tuple)) or hasattr(v, 'tolist'):
            for i, x in enumerate(list(v)):
                if isinstance(x, float) and not math.isfinite(x):
                    bad.append(f'{where}[{i}]')
                elif hasattr(x, 'get_fields_and_field_types'):
                    bad += non_finite_fields(x, f'{where}[{i}].')
    return bad


def _our_topics():
    from sensor_msgs.msg import BatteryState

    from bev_msgs.msg import (
        CycleStatus,
        DriveSample,
        EnergyTotals,
        ModelCalibration,
        PackTruth,
        PowertrainState,
        RangeEstimate,
        SocEstimate,
    )

    return {
        'powertrain_state': PowertrainState,
        'energy_totals': EnergyTotals,
        'model/battery_state': BatteryState,
        'model/open_loop/battery_state': BatteryState,
        'model_calibration': ModelCalibration,
        'pack/truth': PackTruth,
        'pack/battery_state': BatteryState,
        'soc_estimate': SocEstimate,
        'range_estimate': RangeEstimate,
        'ekf/battery_state': BatteryState,
        'drive_sample': DriveSample,
        'cycle_player/status': CycleStatus,
        'bag_player/status': CycleStatus,
    }


@pytest.fixture
def rig(ros_context):
    """Executor + probe node; nodes added with ``rig.add`` are destroyed after the test.
    ``rig.got[topic]`` lists what the probe received on the topics it listens to (``listen``),
    ``rig.diag[node]`` the DiagnosticStatus of each node, in order, ``rig.diag_stamps[node]``
    the stamps [s] of the DiagnosticArrays they came in."""
    from diagnostic_msgs.msg import DiagnosticArray
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from bev_energy_model.nodes.common import data_qos, latched_qos

    class Rig:
        def __init__(self):
            self.ex = SingleThreadedExecutor(context=ros_context)
            self.probe = rclpy.create_node('probe', context=ros_context)
            self.ex.add_node(self.probe)
            self.nodes = []
            self.got = {}
            self.diag = {}
            self.diag_stamps = {}
            self._pubs = {}
            self.probe.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 100)

        def _on_diag(self, msg):
            t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            for st in msg.status:
                self.diag.setdefault(st.hardware_id, []).append(st)
                self.diag_stamps.setdefault(st.hardware_id, []).append(t)

        def listen(self, *topics):
            types = _our_topics()
            for t in topics:
                lst = self.got.setdefault(t, [])
                qos = latched_qos() if t.endswith('status') else data_qos()
                self.probe.create_subscription(types[t], t, lst.append, qos)

        def publisher(self, topic, cls):
            pub = self.probe.create_publisher(cls, topic, data_qos())
            self._pubs[topic] = pub
            return pub

        def add(self, cls, name, **params):
            node = cls(
                name,
                context=ros_context,
                parameter_overrides=[Parameter(k, value=v) for k, v in params.items()],
            )
            self.ex.add_node(node)
            self.nodes.append(node)
            return node

        def spin(self, pred, timeout=10.0):
            return spin_until(self.ex, pred, timeout)

        def connected(self, pub, *topics, timeout=10.0):
            return self.spin(
                lambda: (
                    pub.get_subscription_count() >= 1
                    and all(self.probe.count_publishers(t) >= 1 for t in topics)
                ),
                timeout,
            )

        def all_messages(self):
            return [(t, m) for t, lst in self.got.items() for m in lst]

        def assert_no_nan(self):
            bad = [(t, non_finite_fields(m)) for t, m in self.all_messages()]
            bad = [b for b in bad if b[1]]
            assert not bad, f'non-finite fields published: {bad[:5]}'
            assert sum(len(v) for v in self.got.values()) > 0

        def last_diag(self, node):
            from bev_energy_model.nodes.diagnostics import level_of, values_of

            st = self.diag[node][-1]
            return level_of(st), st.message, values_of(st)

    r = Rig()
    yield r
    for n in r.nodes + [r.probe]:
        r.ex.remove_node(n)
        n.destroy_node()
    r.ex.shutdown()
