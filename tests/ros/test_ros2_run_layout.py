"""`ros2 run bev_energy_model <exe>` compatibility, tested the way ros2run resolves it.

ros2cli has no wheel here, so this does what `ros2 run` does: look the package prefix up in the
ament index, take ``<prefix>/lib/<package>/<executable>``, exec it with ``--ros-args``, and check
the node joins the graph and answers on its topics.
"""

import os
from pathlib import Path
import signal
import subprocess

from ament_index_python.packages import get_package_prefix, get_resource
import pytest
from rosutil import spin_until

from bev_energy_model.pipeline import registry

PACKAGE = 'bev_energy_model'
EXECUTABLES = tuple(registry.script_names())  # every node's executable, pipeline, bev


def executable(name):
    prefix = Path(get_package_prefix(PACKAGE))
    return prefix / 'lib' / PACKAGE / name


def test_packages_are_in_the_ament_index():
    for pkg in (PACKAGE, 'bev_msgs', 'rclpy', 'sensor_msgs', 'std_msgs'):
        content, prefix = get_resource('packages', pkg)
        assert Path(prefix).is_dir(), pkg
    prefix = Path(get_package_prefix(PACKAGE))
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE).is_file()
    assert (prefix / 'share' / PACKAGE / 'package.xml').is_file()


@pytest.mark.parametrize('name', EXECUTABLES)
def test_executables_installed_where_ros2_run_looks(name):
    exe = executable(name)
    assert exe.is_file(), f'{exe} missing'
    assert os.access(exe, os.X_OK), f'{exe} not executable'


def test_model_node_comes_up_and_publishes(ros_context):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import BatteryState

    from bev_energy_model.nodes.common import data_qos, s_to_stamp
    from bev_msgs.msg import DriveSample, PowertrainState

    node_name = f'layout_model_{os.getpid()}'
    proc = subprocess.Popen(
        [
            str(executable('model_node')),
            '--ros-args',
            '-r',
            f'__node:={node_name}',
            '-p',
            'vehicle:=bmw_i3_2014',
            '-p',
            'soc0:=0.8',
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    probe = rclpy.create_node('layout_probe', context=ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(probe)
    states, batteries = [], []
    probe.create_subscription(PowertrainState, 'powertrain_state', states.append, data_qos())
    probe.create_subscription(BatteryState, 'model/battery_state', batteries.append, data_qos())
    pub = probe.create_publisher(DriveSample, 'drive_sample', data_qos())
    try:
        assert spin_until(ex, lambda: node_name in probe.get_node_names(), 20.0), (
            f'{node_name} never appeared in the graph'
        )
        assert spin_until(
            ex,
            lambda: (
                pub.get_subscription_count() >= 1
                and probe.count_publishers('powertrain_state') >= 1
            ),
            10.0,
        )
        for i, v in enumerate([0.0, 1.0, 2.0, 3.0, 4.0]):
            msg = DriveSample(sequence=i, speed_mps=v)
            msg.header.stamp = s_to_stamp(100.0 + i)
            pub.publish(msg)
        assert spin_until(ex, lambda: len(states) >= 5 and len(batteries) >= 5, 10.0), (
            f'got {len(states)} states, {len(batteries)} battery states'
        )
        assert [s.sequence for s in states] == [0, 1, 2, 3, 4]
        assert states[0].soc == pytest.approx(0.8, abs=1e-12)
        assert states[-1].battery_power_w > 0 and states[-1].soc < 0.8
        assert states[3].header.stamp.sec == 103  # stamped with the input's time
        assert batteries[-1].percentage == pytest.approx(states[-1].soc)
        assert batteries[-1].current < 0  # discharging: negative in BatteryState
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            out, _ = proc.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
        probe.destroy_node()
        ex.shutdown()
    assert proc.returncode == 0, out


def test_bad_parameter_at_startup_is_one_clear_error():
    proc = subprocess.run(
        [str(executable('model_node')), '--ros-args', '-p', 'soc0:=2.0'],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert proc.returncode == 2
    assert 'soc0' in proc.stderr
    assert 'Traceback' not in proc.stderr + proc.stdout


def test_unknown_preset_at_startup_is_one_clear_error():
    proc = subprocess.run(
        [str(executable('model_node')), '--ros-args', '-p', 'vehicle:=no_such_car'],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert proc.returncode == 2
    assert 'no_such_car' in proc.stderr
    assert 'Traceback' not in proc.stderr + proc.stdout


def test_bev_cli_help():
    proc = subprocess.run(['bev', '--help'], capture_output=True, text=True, timeout=30)
    assert proc.returncode == 0, proc.stderr
    for cmd in ('simulate', 'run', 'replay', 'bag', 'import-tum', 'report'):
        assert cmd in proc.stdout


@pytest.mark.parametrize('how', ['ros2 run', 'python -m'])
def test_pipeline_executable_runs_the_chain(tmp_path, how):
    """`ros2 run bev_energy_model pipeline` and `python -m bev_energy_model.pipeline`: the chain
    over a one-minute cycle, global `-p` reaching the player, every sample through every stage."""
    import sys

    cycle = tmp_path / 'short.csv'
    rows = ['time_s,speed_mps'] + [f'{t},{min(t, 60 - t, 15) * 0.8:.3f}' for t in range(61)]
    cycle.write_text('\n'.join(rows) + '\n')
    cmd = (
        [str(executable('pipeline'))]
        if how == 'ros2 run'
        else [sys.executable, '-m', 'bev_energy_model.pipeline']
    )
    proc = subprocess.run(
        cmd + ['--ros-args', '-p', f'cycle:={cycle}', '-p', 'rate_hz:=2.0'],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    lines = dict(line.split(': ', 1) for line in proc.stdout.splitlines() if ': ' in line)
    assert lines['samples_published'] == lines['powertrain_states'] == lines['soc_estimates']
    assert int(lines['samples_published']) == 121 and lines['lost_samples'] == '0'


def test_pipeline_executable_help_and_bad_arguments():
    """`--help` prints the usage and runs nothing (it used to run the whole UDDS); an argument
    outside --ros-args is an error, not silently ignored; an unknown -p name is an error."""
    exe = [str(executable('pipeline'))]
    for flag in ('--help', '-h'):
        proc = subprocess.run(exe + [flag], capture_output=True, text=True, timeout=60)
        assert proc.returncode == 0, proc.stderr
        assert proc.stdout.startswith('usage: ros2 run bev_energy_model pipeline')
        assert 'samples_published' not in proc.stdout
    proc = subprocess.run(exe + ['--bogus'], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and 'unrecognized arguments: --bogus' in proc.stderr
    proc = subprocess.run(
        exe + ['--ros-args', '-p', 'no_such_param:=1'], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2 and "no node has a parameter 'no_such_param'" in proc.stderr


def test_pipeline_global_param_beats_the_builders_defaults(tmp_path):
    """`--ros-args -p max_speed:=false` reaches the player although the builder's own default is
    max_speed true (rclpy lets explicit overrides win over global ones, so main() passes them)."""
    cycle = tmp_path / 'short.csv'
    cycle.write_text('time_s,speed_mps\n0,0\n1,2\n2,4\n3,4\n4,2\n5,0\n')
    proc = subprocess.run(
        [str(executable('pipeline'))]
        + ['--ros-args', '-p', f'cycle:={cycle}', '-p', 'max_speed:=false']
        + ['-p', 'speed_factor:=10.0', '-p', 'rate_hz:=2.0'],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    params = next(line for line in proc.stdout.splitlines() if line.startswith('parameters: '))
    assert "'max_speed': False" in params and "'speed_factor': 10.0" in params
