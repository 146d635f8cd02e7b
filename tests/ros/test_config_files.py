"""The documented parameter files and the launch file match what is installed and declared."""

import ast
from pathlib import Path
import subprocess
import sys

from ament_index_python.packages import get_package_prefix, get_package_share_directory
import pytest
import yaml

from bev_energy_model.pipeline import registry

REPO = Path(__file__).resolve().parents[2]
SHARE = Path(get_package_share_directory('bev_energy_model'))
EXES = {n.executable: n.name for n in registry.NODES}  # executable -> default node name
CLASSES = {n.executable: n.cls for n in registry.NODES}


def test_config_files_are_generated_from_the_declarations():
    proc = subprocess.run(
        [sys.executable, str(REPO / 'scripts' / 'gen_config.py'), '--check'],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr


@pytest.mark.parametrize('exe,node', EXES.items())
def test_params_file_loads_into_the_node(ros_context, exe, node, tmp_path):
    import rclpy
    from rclpy.context import Context

    installed = SHARE / 'config' / f'{exe}.yaml'
    assert installed.is_file()
    doc = yaml.safe_load(installed.read_text())
    values = doc[node]['ros__parameters']
    # every key is documented with a comment line just above it
    lines = installed.read_text().splitlines()
    for key in values:
        i = next(k for k, line in enumerate(lines) if line.strip().startswith(f'{key}:'))
        assert lines[i - 1].strip().startswith('#'), key
    mod = __import__(f'bev_energy_model.nodes.{exe}', fromlist=['PARAMS'])
    assert set(values) == {p.name for p in mod.PARAMS}
    # --params-file, as `ros2 run ... --ros-args --params-file` passes it
    # (the recorder's output and the player's bag are run-specific: given on the command line
    # after the file, as a user would; they override the file's value)
    extra = {
        'recorder_node': {'output': str(tmp_path / 'bag')},
        'bag_player_node': {'bag': str(_small_bag(tmp_path))},
    }.get(exe, {})
    args = ['--ros-args', '--params-file', str(installed)]
    for k, v in extra.items():
        args += ['-p', f'{k}:={v}']
    ctx = Context()
    rclpy.init(args=args, context=ctx)
    try:
        n = getattr(mod, CLASSES[exe])(node, context=ctx)
        for key, value in {**values, **extra}.items():
            assert n.get_parameter(key).value == value, key
        n.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


def _small_bag(tmp_path):
    from bev_energy_model.bag.writer import BagWriter
    from bev_msgs.msg import DriveSample

    path = tmp_path / 'in_bag'
    with BagWriter(path) as w:
        w.write_msg('/drive_sample', DriveSample(), 1_000_000_000)
    return path


def test_launch_file_names_only_what_exists():
    """launch/launch_ros have no wheels here; check what pipeline.launch.py refers to."""
    path = SHARE / 'launch' / 'pipeline.launch.py'
    assert path.is_file()
    tree = ast.parse(path.read_text())
    prefix = Path(get_package_prefix('bev_energy_model'))
    nodes = [
        c
        for c in ast.walk(tree)
        if isinstance(c, ast.Call) and getattr(c.func, 'id', None) == 'Node'
    ]
    # the launch file starts what `bev run` runs in one process
    assert sorted(
        kw.value.value for c in nodes for kw in c.keywords if kw.arg == 'executable'
    ) == sorted(n.executable for n in registry.NODES if n.run and not n.option)
    for call in nodes:
        kw = {k.arg: k.value for k in call.keywords}
        exe = kw['executable'].value
        assert (prefix / 'lib' / 'bev_energy_model' / exe).is_file(), exe
        assert kw['name'].value == EXES[exe]
        files = [
            c.args[1].value
            for c in ast.walk(kw['parameters'])
            if isinstance(c, ast.Call)
            and getattr(c.func, 'attr', None) == 'join'
            and len(c.args) == 2
            and isinstance(c.args[1], ast.Constant)
        ]
        assert files == [f'{exe}.yaml']
        assert (SHARE / 'config' / files[0]).is_file()
        # parameters set by the launch file are declared by the node
        mod = __import__(f'bev_energy_model.nodes.{exe}', fromlist=['PARAMS'])
        declared = {p.name for p in mod.PARAMS} | {'use_sim_time'}
        for d in ast.walk(kw['parameters']):
            if isinstance(d, ast.Dict):
                assert {k.value for k in d.keys} <= declared, exe
    imports = {a.module for a in ast.walk(tree) if isinstance(a, ast.ImportFrom)}
    assert imports == {
        'ament_index_python.packages',
        'bev_energy_model.pipeline',  # registry.RECORDED: what the recorder records
        'bev_energy_model.nodes.launch_process',  # SIGINT in the ros2 launch process itself
        'launch',
        'launch.actions',
        'launch.conditions',
        'launch.substitutions',
        'launch_ros.actions',
        'launch_ros.parameter_descriptions',  # ParameterValue: typed launch arguments
    }
    # and every module it imports exists (a moved module once passed here from a stale install)
    import importlib.util

    plain = {n.name for a in ast.walk(tree) if isinstance(a, ast.Import) for n in a.names}
    for name in imports | plain:
        assert importlib.util.find_spec(name) is not None, name
