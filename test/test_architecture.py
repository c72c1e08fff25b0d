"""The layout holds: each room imports only the rooms below it, ROS only where ROS belongs,
only the commands print, no import cycles, modules of one screenful of ideas (at most 500
lines). Read from the source with ``ast``; nothing is imported."""
from __future__ import annotations

import ast
from functools import lru_cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ('mip_control', 'mip_sim')
# rclpy and the message/interface packages of a ROS 2 install
ROS_MODULES = {'rclpy', 'rcl_interfaces', 'sensor_msgs', 'geometry_msgs', 'nav_msgs',
               'std_srvs', 'std_msgs', 'diagnostic_msgs', 'rosgraph_msgs',
               'builtin_interfaces', 'visualization_msgs', 'tf2_msgs'}
MAX_LINES = 500

#: The rooms of the house and what each may import of the project, bottom to top. A room
#: is a sub-package or a top-level module; ``mip_sim.plant_sim`` (the plant's node) lives
#: with the nodes. Nothing imports ``cli`` but ``cli``: a node never imports a command.
_PURE = {'conventions', 'parameters', 'models', 'control'}
LAYERS = {
    'conventions': set(),
    'scenario': set(),
    'parameters': {'conventions'},
    'models': {'parameters', 'conventions'},
    'control': {'models', 'parameters', 'conventions'},
    'config': {'models', 'parameters', 'conventions'},
    'reference': {'config', 'models', 'parameters', 'conventions'},
    'bags': {'conventions'},
    'view': {'config', 'models', 'parameters', 'conventions'},
    'sim': _PURE | {'config', 'scenario'},
    'analysis': _PURE | {'config', 'scenario', 'bags', 'view', 'sim'},
    'identify': _PURE | {'config', 'bags', 'analysis'},
    'sweep': _PURE | {'config', 'scenario', 'sim', 'analysis'},
    'ros': _PURE | {'config', 'scenario', 'bags', 'view', 'sim', 'analysis', 'identify'},
    'bench': _PURE | {'config', 'scenario', 'bags', 'view', 'sim', 'analysis', 'ros'},
    'cli': _PURE | {'config', 'reference', 'scenario', 'bags', 'view', 'sim', 'analysis',
                    'identify', 'sweep', 'ros', 'bench'},
}
#: Where rclpy and the ROS messages may be imported: the nodes and their glue, the bench of
#: the ROS graph, and the commands that start or join a graph.
ROS_ROOMS = {'ros', 'bench', 'cli'}


def room(module: str) -> str:
    """The room of a project module (``mip_control.ros.graph`` -> ``ros``)."""
    if module == 'mip_sim.plant_sim':
        return 'ros'
    if module.split('.')[0] == 'mip_sim':
        return 'sim'
    return module.split('.')[1]


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob('*.py')):
            parts = path.relative_to(ROOT).with_suffix('').parts
            name = '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)
            out[name] = path
    return out


MODULES = _modules()


@lru_cache(maxsize=None)
def _tree(path: Path) -> ast.Module:
    """The parsed module, once per worker (parsed when a test first asks, not at collection)."""
    return ast.parse(path.read_text(), str(path))


@lru_cache(maxsize=None)
def imports(name: str) -> frozenset[str]:
    """Every module ``name`` imports, wherever in the file (lazy imports count)."""
    path = MODULES[name]
    tree = _tree(path)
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
    return frozenset(found)


def test_the_scan_sees_the_project():
    assert 'mip_control.control.balance' in MODULES and 'mip_sim.closed_loop' in MODULES
    assert 'rclpy' in {m.split('.')[0] for m in imports('mip_control.ros.lifecycle')}
    assert 'mip_control.bags.reader' in imports('mip_control.analysis.runs')
    assert len(MODULES) > 40


def test_every_module_has_a_room():
    rooms = {name: room(name) for name in MODULES if name not in PACKAGES}
    assert not {n: r for n, r in rooms.items() if r not in LAYERS}
    assert set(rooms.values()) == set(LAYERS)


@pytest.mark.parametrize('name', sorted(n for n in MODULES if n not in PACKAGES))
def test_each_room_imports_only_the_rooms_below_it(name):
    mine = room(name)
    project = {m for m in imports(name) if m.split('.')[0] in PACKAGES and m not in PACKAGES}
    upward = sorted(m for m in project if room(m) != mine and room(m) not in LAYERS[mine])
    assert not upward, f'{name} ({mine}) imports {upward}; {mine} may import {sorted(LAYERS[mine])}'


@pytest.mark.parametrize('name', sorted(n for n in MODULES if n not in PACKAGES))
def test_ros_only_in_the_nodes_the_bench_and_the_commands(name):
    ros = sorted(m for m in imports(name) if m.split('.')[0] in ROS_MODULES)
    assert room(name) in ROS_ROOMS or not ros, (name, ros)


def _prints(path: Path) -> list[int]:
    tree = _tree(path)
    return [n.lineno for n in ast.walk(tree) if isinstance(n, ast.Call)
            and isinstance(n.func, ast.Name) and n.func.id == 'print']


#: Libraries that print: a node's ``main`` says why it cannot start (one line on stderr),
#: the bench's task runners hand their JSON results to their parent processes.
PRINT_ALLOWED = {'mip_control.ros.lifecycle', 'mip_control.bench.graph',
                 'mip_control.bench.bare_loop'}


@pytest.mark.parametrize('name', sorted(n for n in MODULES if n not in PACKAGES))
def test_only_the_commands_print(name):
    if room(name) == 'cli' or name in PRINT_ALLOWED:
        return
    assert not _prints(MODULES[name]), f'{name} prints (lines {_prints(MODULES[name])})'


def test_no_import_cycles():
    graph = {name: {m for m in deps if m in MODULES and m != name}
             for name, deps in ((n, imports(n)) for n in MODULES)}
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


def test_the_layout_page_tables_the_rooms():
    """docs/layout.md's table of rooms is LAYERS, bottom to top."""
    import re
    rows = [line.split('|') for line in (ROOT / 'docs' / 'layout.md').read_text().splitlines()
            if re.match(r'^\| `\w+` \|', line)]
    table = {re.fullmatch(r' `(\w+)` ', r[1]).group(1): set(re.findall(r'`(\w+)`', r[3]))
             for r in rows}
    assert list(table) == list(LAYERS)
    assert table == LAYERS
