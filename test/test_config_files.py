"""The shipped params files against the node tables, and the generated parameter reference.

Every key of ``config/*.yaml`` is a declared parameter of the node it is under (``/**``:
of at least one node), and equals that node's default unless its comment says it is an
``override`` (so a default changed in the table cannot silently leave a stale copy in a
file, and a file cannot quietly diverge from the documented default).
"""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from mip_control.config import BUILTIN_PARAMETERS, load_config, node_specs
from mip_control.parameters.files import params_file_sections
from mip_control.parameters.spec import coerce
from mip_control.parameters.tables import NODE_NAMES
from mip_control.reference import interface_markdown, parameters_markdown

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = sorted((ROOT / 'config').glob('*.yaml'))


def _comments(path: Path) -> dict[tuple[str, str], str]:
    """``{(section, dotted key): trailing comment}`` of a params file (block style)."""
    out, stack, section = {}, [], None
    for line in path.read_text().splitlines():
        m = re.match(r'^(\s*)([^\s#:][^:]*):(.*)$', line)
        if not m:
            continue
        indent, key, rest = len(m.group(1)), m.group(2).strip(), m.group(3)
        if indent == 0:
            section, stack = key.rsplit('/', 1)[-1] if key != '/**' else '/**', []
            continue
        stack = [(i, k) for i, k in stack if i < indent]
        value, _, comment = rest.partition('#')
        if value.strip():                          # a leaf
            names = [k for _, k in stack if k != 'ros__parameters'] + [key]
            out[(section, '.'.join(names))] = comment.strip()
        else:
            stack.append((indent, key))
    return out


def test_comment_reader_sees_every_leaf():
    path = ROOT / 'config' / 'mip.yaml'
    comments = _comments(path)
    sections = params_file_sections(path)
    leaves = {(s, k) for s, body in sections.items() for k in body}
    assert leaves == set(comments)
    assert 'mass of the pendulum' in comments[('/**', 'pendulum.M_P')]


@pytest.mark.parametrize('path', CONFIGS, ids=lambda p: p.name)
def test_every_key_is_a_declared_parameter_of_its_node(path):
    cfg = load_config(path)
    specs = {n: node_specs(n, cfg.model_name(n)) for n in NODE_NAMES}
    for section, body in params_file_sections(path).items():
        nodes = NODE_NAMES if section == '/**' else (section,)
        assert set(nodes) <= set(NODE_NAMES), f'{path.name}: unknown node section {section}'
        for key in body:
            declared = [n for n in nodes if key in specs[n]]
            assert declared or key in BUILTIN_PARAMETERS, \
                f'{path.name}: {section} {key} is not a parameter of {", ".join(nodes)}'


@pytest.mark.parametrize('path', CONFIGS, ids=lambda p: p.name)
def test_values_equal_the_defaults_unless_marked_override(path):
    cfg = load_config(path)
    comments = _comments(path)
    checked = 0
    for section, body in params_file_sections(path).items():
        nodes = NODE_NAMES if section == '/**' else (section,)
        for key, value in body.items():
            for node in nodes:
                spec = node_specs(node, cfg.model_name(node)).get(key)
                if spec is None or spec.required:
                    continue
                checked += 1
                differs = coerce(spec, value) != spec.default
                marked = 'override' in comments[(section, key)].lower()
                assert differs == marked, (
                    f"{path.name}: {section} {key} = {value!r}, default {spec.default!r}: "
                    + ('mark it as an override in its comment' if differs
                       else 'equal to the default, yet marked override'))
    assert checked > 30


def test_parameter_reference_is_generated():
    doc = ROOT / 'docs' / 'parameters.md'
    assert doc.read_text() == parameters_markdown(), \
        'docs/parameters.md is stale: mip params --markdown > docs/parameters.md'


def test_interface_reference_is_generated():
    doc = ROOT / 'docs' / 'interface.md'
    assert doc.read_text() == interface_markdown(), \
        'docs/interface.md is stale: mip params --interface > docs/interface.md'
