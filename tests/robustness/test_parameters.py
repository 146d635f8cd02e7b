"""Parameter faults: at start-up one clear error line and exit code 2 (every installed
executable, as `ros2 run` starts it); at run time rejected with a reason, old value kept."""

import os
from pathlib import Path
import subprocess
import sys

import pytest

pytest.importorskip('rclpy', reason='rclpy not importable: run the tests through `make test`')
pytestmark = pytest.mark.ros

from rclpy.parameter import Parameter  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
LIB = REPO / 'ros2_ws' / 'install' / 'bev_energy_model' / 'lib' / 'bev_energy_model'


def _cases(tmp, bag):
    ra = '--ros-args'
    out = str(tmp / 'rec')
    return [
        ('model_node', [ra, '-p', 'soc0:=2.0'], 'soc0'),
        ('model_node', [ra, '-p', 'max_speed_mps:=fast'], 'max_speed_mps'),
        ('model_node', [ra, '-p', 'diag_warn_reject_ratio:=1.5'], 'diag_warn_reject_ratio'),
        ('cycle_player_node', [ra, '-p', 'rate_hz:=5000.0'], 'rate_hz'),
        ('cycle_player_node', [ra, '-p', 'repeat:=abc'], 'repeat'),
        ('pack_sim_node', [ra, '-p', 'r0_scale:=100.0'], 'r0_scale'),
        ('pack_sim_node', [ra, '-p', 'seed:=x'], 'seed'),
        ('ekf_node', [ra, '-p', 'gate_probability:=2.0'], 'gate_probability'),
        ('ekf_node', [ra, '-p', 'voltage_margin_v:=abc'], 'voltage_margin_v'),
        (
            'recorder_node',
            [ra, '-p', f'output:={out}', '-p', 'chunk_size_kib:=0'],
            'chunk_size_kib',
        ),
        (
            'recorder_node',
            [ra, '-p', f'output:={out}', '-p', 'compression:=brotli'],
            'compression',
        ),
        ('bag_player_node', [ra, '-p', f'bag:={bag}', '-p', 'rate:=0.0'], 'rate'),
        ('bag_player_node', [ra, '-p', f'bag:={bag}', '-p', 'window:=many'], 'window'),
        ('arrival_node', [ra, '-p', 'min_soc:=2.0'], 'min_soc'),
        ('arrival_node', [ra, '-p', f'route_file:={tmp / "no_route.csv"}'], 'route_file'),
        ('pipeline', [ra, '-p', 'soc0:=2.0'], 'soc0'),
        ('pipeline', [ra, '-p', 'max_accel_mps2:=abc'], 'max_accel_mps2'),
        (
            'bev',
            ['run', '--cycle', 'udds', '--out', str(tmp / 'run'), '-p', 'energy_model:soc0:=2.0'],
            'soc0',
        ),
        (
            'bev',
            [
                'run',
                '--cycle',
                'udds',
                '--out',
                str(tmp / 'run'),
                '-p',
                'energy_model:max_speed_mps:=fast',
            ],
            'max_speed_mps',
        ),
    ]


def test_every_executable_exits_2_with_one_error_line(tmp_path, small_bag):
    exes = sorted(p.name for p in LIB.iterdir() if p.is_file())
    cases = _cases(tmp_path, small_bag)
    assert {c[0] for c in cases} == set(exes), 'a case for every installed executable'
    env = dict(os.environ)
    # the source tree first (the installed copy may predate the working tree)
    env['PYTHONPATH'] = str(REPO / 'bev_energy_model') + os.pathsep + env.get('PYTHONPATH', '')
    procs = [
        (
            c,
            subprocess.Popen(
                [sys.executable, str(LIB / c[0])] + c[1],
                env=env,
                cwd=tmp_path,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            ),
        )
        for c in cases
    ]
    failures = []
    for (exe, args, param), p in procs:
        try:
            _, err = p.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            p.kill()
            failures.append((exe, args, 'hung'))
            continue
        errors = [ln for ln in err.splitlines() if ln.startswith('error:') or ': error:' in ln]
        if p.returncode != 2 or len(errors) != 1 or param not in errors[0] or 'Traceback' in err:
            failures.append((exe, args, p.returncode, err[-600:]))
    assert not failures, failures
    assert not (tmp_path / 'rec').exists()  # nothing created on a bad configuration


def _nodes():
    from bev_energy_model.nodes.cycle_player_node import CyclePlayerNode
    from bev_energy_model.nodes.ekf_node import EkfNode
    from bev_energy_model.nodes.model_node import ModelNode
    from bev_energy_model.nodes.pack_sim_node import PackSimNode
    from bev_energy_model.nodes.recorder_node import RecorderNode

    return [
        (ModelNode, {}, 'max_accel_mps2', 200.0, 'x'),
        (CyclePlayerNode, {'wait_for_subscribers': 5}, 'speed_factor', 0.0, 'fast'),
        (PackSimNode, {}, 'time_jump_reset_s', -1.0, 'x'),
        (EkfNode, {}, 'measurement_timeout_s', 0.0, True),
        (EkfNode, {}, 'voltage_margin_v', -1.0, 'x'),
        (RecorderNode, {}, 'flush_interval_s', -1.0, 'x'),
    ]


@pytest.mark.parametrize('index', range(6))
def test_run_time_changes_rejected_with_a_reason(ros_context, tmp_path, index):
    cls, extra, name, out_of_range, wrong_type = _nodes()[index]
    if cls.__name__ == 'RecorderNode':
        extra = {'output': str(tmp_path / 'bag')}
    node = cls(
        'n',
        context=ros_context,
        parameter_overrides=[Parameter(k, value=v) for k, v in extra.items()],
    )
    try:
        for pname, bad in [
            (name, out_of_range),
            (name, wrong_type),
            ('diag_warn_reject_ratio', 2.0),
            ('diag_error_reject_ratio', 'high'),
            ('diag_period_s', 5.0),
        ]:  # read-only
            old = node.params[pname]
            res = node.set_parameters([Parameter(pname, value=bad)])[0]
            assert not res.successful and res.reason, (pname, bad)
            assert node.params[pname] == old and node.get_parameter(pname).value == old
        assert node.set_parameters([Parameter('diag_warn_reject_ratio', value=0.2)])[0].successful
        assert node.params['diag_warn_reject_ratio'] == 0.2
    finally:
        close = getattr(node, 'close', None)
        if close:
            close()
        node.destroy_node()
