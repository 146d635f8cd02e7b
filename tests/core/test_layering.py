"""The floors of the package, read from the imports of its source (ast, nothing is imported):

    commands / cli      the command line
    pipeline            orchestration (between commands and nodes)
    nodes               thin ROS wrappers
    fleet               bev fleet's workers and results (no ROS: a Dask worker needs no rclpy)
    report, bag         bags and reports (no ROS node code)
    core                the physics: pure Python + numpy
    (base)              the package root and ``errors``: every floor may import them, they
                        import nothing of ours

* ``core/`` imports nothing of ours outside core, and no ROS (rclpy, *_msgs, ...) anywhere;
* ``bag/`` imports only core (and bag), and no ROS when it is imported: the functions that
  serialize ROS messages import rclpy inside themselves, so reading and writing bags of raw
  bytes works without ROS;
* ``report/`` imports no ROS and nothing of nodes / pipeline / commands;
* ``nodes/`` imports nothing of pipeline / commands / cli; ``pipeline/`` nothing of commands.

Every import counts, also those inside functions (they run up a floor just the same), except
where a rule says "when it is imported" (module level: outside function bodies).
"""

import ast
from pathlib import Path

PKG = 'bev_energy_model'
SRC = Path(__file__).resolve().parents[2] / 'bev_energy_model' / PKG
FLOORS = ('core', 'bag', 'report', 'fleet', 'nodes', 'pipeline', 'commands', 'cli')
BASE = ('', 'errors')  # the package root (__version__) and the shared start-up error
_ROS_TOP = {
    'rclpy',
    'rosidl_runtime_py',
    'rosidl_parser',
    'ament_index_python',
    'rosbag2_py',
    'launch',
    'launch_ros',
}


def _is_ros(name):
    top = name.split('.')[0]
    return top in _ROS_TOP or top.endswith(('_msgs', '_srvs', '_interfaces'))


def _module_name(path):
    rel = path.relative_to(SRC.parent).with_suffix('')
    parts = list(rel.parts)
    if parts[-1] == '__init__':
        parts.pop()
    return '.'.join(parts)


class _Imports(ast.NodeVisitor):
    """(imported module, line, at module level?) of every import of one file, relative imports
    resolved against the file's package."""

    def __init__(self, module, is_pkg):
        self.package = module if is_pkg else module.rpartition('.')[0]
        self.found = []
        self._depth = 0

    def _func(self, node):
        self._depth += 1
        self.generic_visit(node)
        self._depth -= 1

    visit_FunctionDef = visit_AsyncFunctionDef = visit_Lambda = _func

    def visit_Import(self, node):
        for a in node.names:
            self.found.append((a.name, node.lineno, self._depth == 0))

    def visit_ImportFrom(self, node):
        if node.level:
            base = self.package.split('.')
            base = base[: len(base) - node.level + 1]
            mod = '.'.join(base + ([node.module] if node.module else []))
        else:
            mod = node.module
        if node.module is None:  # from . import a, b: the submodules
            for a in node.names:
                self.found.append((f'{mod}.{a.name}', node.lineno, self._depth == 0))
        else:
            self.found.append((mod, node.lineno, self._depth == 0))


def _all_imports():
    out = {}
    for path in sorted(SRC.rglob('*.py')):
        module = _module_name(path)
        v = _Imports(module, path.name == '__init__.py')
        v.visit(ast.parse(path.read_text(encoding='utf-8'), filename=str(path)))
        out[module] = v.found
    return out


IMPORTS = _all_imports()


def _floor(module):
    """'core', 'bag', ... for a module of ours; '' for the package root; None otherwise."""
    if module == PKG:
        return ''
    if module.startswith(PKG + '.'):
        return module.split('.')[1]
    return None


def _violations(floor, bad, module_level_only=False):
    """'module:line imports name' for every import of a module of ``floor`` that ``bad(name)``
    flags."""
    return [
        f'{mod}:{line} imports {name}'
        for mod, found in IMPORTS.items()
        if _floor(mod) == floor
        for name, line, top in found
        if (top or not module_level_only) and bad(name)
    ]


def _ours_outside(*allowed):
    def bad(name):
        f = _floor(name)
        return f is not None and f not in BASE and f not in allowed

    return bad


def test_the_walk_sees_the_package():
    assert {_floor(m) for m in IMPORTS} <= set(FLOORS) | set(BASE), sorted(IMPORTS)
    assert f'{PKG}.core.model.streaming' in IMPORTS and f'{PKG}.nodes.model_node' in IMPORTS
    found = dict((n, top) for n, _, top in IMPORTS[f'{PKG}.core.model.vectorized'])
    assert found[f'{PKG}.core.model.streaming'] is True  # relative import resolved
    found = {n: top for n, _, top in IMPORTS[f'{PKG}.bag.writer']}
    assert found['rclpy.serialization'] is False  # inside a function


def test_base_imports_nothing_of_ours():
    for floor in BASE:
        assert _violations(floor, lambda name: _floor(name) is not None) == []


def test_core_imports_only_core_and_no_ros():
    assert _violations('core', _ours_outside('core')) == []
    assert _violations('core', _is_ros) == []


def test_bag_imports_only_core_and_no_ros_when_imported():
    assert _violations('bag', _ours_outside('bag', 'core')) == []
    assert _violations('bag', _is_ros, module_level_only=True) == []


def test_report_imports_no_ros_and_no_nodes():
    assert _violations('report', _is_ros) == []
    assert _violations('report', _ours_outside('report', 'bag', 'core')) == []


def test_nodes_do_not_import_commands_or_pipeline():
    assert _violations('nodes', _ours_outside('nodes', 'bag', 'core')) == []


def test_pipeline_does_not_import_commands():
    assert (
        _violations('pipeline', _ours_outside('pipeline', 'nodes', 'report', 'bag', 'core')) == []
    )


def test_fleet_imports_no_ros_and_no_nodes():
    """bev fleet's workers run core.chain: no rclpy, no messages, nothing of nodes / pipeline."""
    assert _violations('fleet', _is_ros) == []
    assert _violations('fleet', _ours_outside('fleet', 'report', 'bag', 'core')) == []
