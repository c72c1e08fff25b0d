"""Every name the prose mentions exists: the repository stands alone.

Read from the docstrings, comments and string literals of every Python file, and from
README.md and docs/*.md:

- a dotted ``mip_control.…`` / ``mip_sim.…`` name imports: a module, or an attribute of
  one (a function, a class, a class attribute);
- a relative repository path (``config/mip.yaml``, ``docs/interface.md``,
  ``mip_control/control/ops.py``, ``test/test_tracking.py``; ``config/*.yaml`` as a glob)
  exists, and so does a path inside the package written from a sub-package
  (``control/ops.py``, ``ros/graph.py``);
- a Markdown link to a file (relative to the page) points at one;
- nothing refers to a file outside the repository (a specification kept beside it, a
  folder shared above it).

This file's own examples of wrong names are left out of the scan.
"""
from __future__ import annotations

import ast
import importlib
import io
import re
import tokenize
from functools import lru_cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PY_FILES = sorted(p for d in ('mip_control', 'mip_sim', 'test') for p in (ROOT / d).rglob('*.py')
                  if p != Path(__file__).resolve())
PY_FILES += [ROOT / 'setup.py']
MD_FILES = [ROOT / 'README.md', *sorted((ROOT / 'docs').glob('*.md'))]
TOP = sorted(p.name for p in ROOT.iterdir() if p.is_dir() and not p.name.startswith('.')
             and p.name not in ('build', 'install', 'log', 'runs'))
SUBPACKAGES = sorted({p.parent.name for p in (ROOT / 'mip_control').glob('*/*.py')})

DOTTED = re.compile(r'(?<![\w./-])(?:mip_control|mip_sim)(?:\.[A-Za-z_]\w*)+')
REPO_PATH = re.compile(r'(?<![\w./<$-])(?:' + '|'.join(map(re.escape, TOP)) +
                       r'|\.ci)/[\w.*/-]*[\w*/]')
PACKAGE_PATH = re.compile(r'(?<![\w./<$-])(?:' + '|'.join(SUBPACKAGES) + r'|tools)/[\w/]*\w\.py\b')
MD_LINK = re.compile(r'\]\(([^)\s#]+)(?:#[^)]*)?\)')
OUTSIDE = re.compile(r'SPEC\.md|\.\./shared')


def _python_text(path: Path) -> list[tuple[int, str]]:
    """``(line, text)`` of every comment and string literal of a Python file."""
    source = path.read_text()
    out = [(n.lineno, n.value) for n in ast.walk(ast.parse(source))
           if isinstance(n, ast.Constant) and isinstance(n.value, str)]
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            out.append((tok.start[0], tok.string))
    return out


@lru_cache(maxsize=None)
def texts() -> tuple[tuple[Path, int, str], ...]:
    """Every comment, string and Markdown line, read when a test first asks (not at collection)."""
    out = [(p, line, text) for p in PY_FILES for line, text in _python_text(p)]
    for p in MD_FILES:
        out += [(p, k + 1, line) for k, line in enumerate(p.read_text().splitlines())]
    return tuple(out)


@lru_cache(maxsize=None)
def resolves(dotted: str) -> bool:
    """``dotted`` is a module, or an attribute chain under the longest module prefix."""
    parts = dotted.split('.')
    for k in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module('.'.join(parts[:k]))
        except ImportError:
            continue
        for name in parts[k:]:
            if not hasattr(obj, name):
                return False
            obj = getattr(obj, name)
        return True
    return False


def _exists(relative: str, base: Path = ROOT) -> bool:
    relative = relative.rstrip('/')
    if '*' in relative:
        return any(base.glob(relative))
    return (base / relative).exists()


def _found(pattern, check) -> list[str]:
    bad = []
    for path, line, text in texts():
        for m in pattern.finditer(text):
            if not check(m.group(0), path):
                at = line + text.count('\n', 0, m.start())
                bad.append(f'{path.relative_to(ROOT)}:{at}: {m.group(0)}')
    return sorted(set(bad))


def test_the_scan_sees_the_prose():
    joined = '\n'.join(t for _, _, t in texts())
    assert 'mip_control.conventions.interface' in joined and 'docs/interface.md' in joined
    assert len(DOTTED.findall(joined)) > 100 and len(REPO_PATH.findall(joined)) > 100
    assert 'mip_control' in TOP and 'docs' in TOP
    assert {'control', 'bags', 'analysis', 'cli'} <= set(SUBPACKAGES)
    # the checks see through a wrong name
    assert resolves('mip_control.bags.writer.BagWriter.flush')
    assert not resolves('mip_control.bags.writer.BagWriter.no_such_method')
    assert not resolves('mip_control.metrics.summary') and not resolves('mip_control.tools')
    assert REPO_PATH.findall('see `test/test_tracking.py`, and config/*.yaml.') == [
        'test/test_tracking.py', 'config/*.yaml']
    assert PACKAGE_PATH.findall('(`tools/steps.py`, mip_control/ros/graph.py)') == [
        'tools/steps.py']


def test_every_dotted_name_imports():
    assert _found(DOTTED, lambda name, _: resolves(name)) == []


def test_every_repository_path_exists():
    assert _found(REPO_PATH, lambda rel, _: _exists(rel)) == []


def test_every_path_inside_the_package_exists():
    assert _found(PACKAGE_PATH, lambda rel, _: _exists(rel, ROOT / 'mip_control')) == []


@pytest.mark.parametrize('page', MD_FILES, ids=lambda p: p.name)
def test_every_markdown_link_to_a_file_resolves(page):
    bad = [m.group(1) for m in MD_LINK.finditer(page.read_text())
           if '://' not in m.group(1) and not m.group(1).startswith('mailto:')
           and not _exists(m.group(1), page.parent)]
    assert bad == []


def test_nothing_refers_to_a_file_outside_the_repository():
    assert _found(OUTSIDE, lambda *_: False) == []
