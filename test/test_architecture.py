"""The layout holds: ROS only where ROS belongs, no import cycles, modules of one screenful
of ideas (at most 500 lines). Read from the source with ``ast``; nothing is imported."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ('mip_control', 'mip_sim')
# rclpy and the message/interface packages of a ROS 2 install
ROS_MODULES = {'rclpy', 'rcl_interfaces', 'sensor_msgs', 'geometry_msgs', 'nav_msgs',
               'std_srvs', 'std_msgs', 'diagnostic_msgs', 'rosgraph_msgs',
               'builtin_interfaces', 'visualization_msgs', 'tf2_msgs'}
# where they may appear: the ROS sub-package, the command-line tools, the plant's node
ROS_ALLOWED = ('mip_control.ros.', 'mip_control.tools.', 'mip_sim.plant_sim')
MAX_LINES = 500


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob('*.py')):
            parts = path.relative_to(ROOT).with_suffix('').parts
            name = '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)
            out[name] = path
    return out


MODULES = _modules()


def _imports(path: Path, name: str) -> set[str]:
    """Every module ``path`` imports, wherever in the file (lazy imports count)."""
    tree = ast.parse(path.read_text(), str(path))
    package = name if path.name == '__init__.py' else name.rpartition('.')[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ''
            if node.level:
                up = package.split('.')
                base = '.'.join(up[:len(up) - node.level + 1] + ([base] if base else []))
            found.add(base)
            found.update(f'{base}.{a.name}' for a in node.names)
    return found


IMPORTS = {name: _imports(path, name) for name, path in MODULES.items()}


def test_the_scan_sees_the_project():
    assert 'mip_control.control.balance' in MODULES and 'mip_sim.closed_loop' in MODULES
    assert 'rclpy' in {m.split('.')[0] for m in IMPORTS['mip_control.ros.lifecycle']}
    assert len(MODULES) > 40


def test_ros_only_in_the_ros_and_cli_subpackages():
    offenders = {name: sorted(m for m in deps if m.split('.')[0] in ROS_MODULES)
                 for name, deps in IMPORTS.items()
                 if not (name + '.').startswith(ROS_ALLOWED) and name != 'mip_sim.plant_sim'}
    offenders = {k: v for k, v in offenders.items() if v}
    assert not offenders, offenders


def test_maths_modules_never_import_ros_or_cli():
    """models, control, parameters and the simulator's maths depend on nothing above them."""
    pure = [n for n in MODULES if n.startswith(('mip_control.models', 'mip_control.control',
                                                'mip_control.parameters'))
            or n in ('mip_sim.integrator', 'mip_sim.sensors', 'mip_sim.simulator',
                     'mip_sim.closed_loop', 'mip_control.conventions')]
    assert len(pure) > 15
    for name in pure:
        upward = sorted(m for m in IMPORTS[name]
                        if m.startswith(('mip_control.ros', 'mip_control.tools')))
        assert not upward, (name, upward)


def test_no_import_cycles():
    graph = {name: {m for m in deps if m in MODULES and m != name}
             for name, deps in IMPORTS.items()}
    # a package's __init__ is not an edge of its own: importing a.b.c imports a.b
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for m in sorted(graph[n]):
            if state.get(m) == 1:
                raise AssertionError('import cycle: ' + ' -> '.join(stack[stack.index(m):]
                                                                     + [m]))
            if m not in state:
                visit(m)
        stack.pop()
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n)


@pytest.mark.parametrize('name', sorted(MODULES))
def test_module_size(name):
    lines = MODULES[name].read_text().count('\n')
    assert lines <= MAX_LINES, f'{name}: {lines} lines'
