"""A plain (non-editable) ``pip install`` works from any directory: every sub-package is
installed, the packaged config is found where pip puts it, and a feature whose extra is
missing says in one line which extra to install."""
from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
import venv
from pathlib import Path

import pytest
from setuptools import find_packages

from mip_control.cli.main import main

ROOT = Path(__file__).resolve().parents[1]
#: What a copy of the checkout leaves out: environments, build and run output, caches.
NOT_SOURCE = ('.venv', '.git', 'build', 'install', 'log', 'runs', '*.egg-info', '__pycache__',
              '.pytest_cache', '.notes')


def test_every_directory_of_modules_is_an_installed_package():
    """setup.py's find_packages sees only directories with an ``__init__.py``: one
    without is left out of a wheel (``mip`` then fails on ``import mip_control.cli``)."""
    found = set(find_packages(str(ROOT), include=['mip_control', 'mip_control.*', 'mip_sim',
                                                  'mip_sim.*']))
    dirs = {'.'.join(p.parent.relative_to(ROOT).parts)
            for pkg in ('mip_control', 'mip_sim') for p in (ROOT / pkg).rglob('*.py')
            if '__pycache__' not in p.parts}
    assert dirs == found, sorted(dirs - found)


def _files_module_at(site: Path):
    """mip_control.parameters.files as if installed in ``site`` (a copy, imported)."""
    target = site / 'mip_control' / 'parameters' / 'files.py'
    target.parent.mkdir(parents=True)
    shutil.copy(ROOT / 'mip_control' / 'parameters' / 'files.py', target)
    spec = importlib.util.spec_from_file_location('installed_files', target)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _share(prefix: Path, text: str) -> Path:
    path = prefix / 'share' / 'mip_balance' / 'config' / 'mip.yaml'
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def test_the_config_is_found_where_an_install_put_it(tmp_path, monkeypatch):
    prefix, ament = tmp_path / 'prefix', tmp_path / 'ament'
    files = _files_module_at(prefix / 'lib' / 'python3.11' / 'site-packages')
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(ament))
    monkeypatch.setattr(sys, 'prefix', str(tmp_path / 'elsewhere'))
    with pytest.raises(FileNotFoundError, match='not found; looked at: mip.yaml, '):
        files.config_path('mip.yaml')
    in_ament = _share(ament, 'ament')
    assert files.config_path('mip.yaml') == in_ament          # a ROS 2 install
    in_sys_prefix = _share(tmp_path / 'elsewhere', 'sys.prefix')
    assert files.config_path('mip.yaml') == in_sys_prefix
    own = _share(prefix, 'own')                                 # pip install (--user, ...)
    assert files.config_path('mip.yaml') == own
    assert files.config_dirs() == [own.parent, in_sys_prefix.parent, in_ament.parent]


def test_the_source_tree_comes_first():
    from mip_control.parameters.files import config_dirs, config_path
    assert config_dirs()[0] == ROOT / 'config'
    assert config_path('twsbt.yaml') == ROOT / 'config' / 'twsbt.yaml'


@pytest.mark.parametrize('argv, command', [
    (['view', '--layout', 'OUT.json'], 'mip view --layout'),
    (['view'], 'mip view'),
    (['run', '--foxglove', '--duration', '1', '--no-record'], 'mip run --foxglove'),
])
def test_the_live_view_without_foxglove_names_the_extra(monkeypatch, capsys, tmp_path,
                                                          argv, command):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setitem(sys.modules, 'foxglove', None)        # import foxglove fails
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err == (f"mip {argv[0]}: error: {command} needs foxglove-sdk: pip install "
                   "'mip_balance[view]'\n")
    assert not list(tmp_path.iterdir())                       # nothing written or started


@pytest.mark.slow
def test_a_command_without_rclpy_names_the_ros_install_or_the_extra(tmp_path):
    code = ('import sys; sys.modules["rclpy"] = None; from mip_control.cli.main import main; '
            'sys.exit(main(["run", "--duration", "1", "--no-record"]))')
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            cwd=tmp_path, timeout=60)
    assert result.returncode == 2, result.stderr
    assert result.stderr.startswith('mip run: error: mip run needs rclpy of ROS 2 Jazzy: '
                                    'source a ROS 2 Jazzy install')
    assert result.stderr.count('\n') == 1 and "pip install 'mip_balance[venv]'" in result.stderr


def _run(cmd, cwd, env, timeout=120):
    result = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True,
                            timeout=timeout)
    assert result.returncode == 0, f'{cmd}: {result.returncode}\n{result.stdout}\n{result.stderr}'
    return result.stdout


def _site_dirs() -> list[str]:
    """The running environment's site-packages (rclpy, numpy, ...; its mip_balance is an
    editable install, whose finder a path in a .pth does not load)."""
    return [p for p in sys.path if ('site-packages' in p or 'dist-packages' in p)
            and Path(p).is_dir()]


@pytest.mark.slow
def test_a_plain_install_runs_from_any_directory(tmp_path, domain_id):
    """The wheel that ``pip install .`` builds, installed non-editable in a fresh venv and
    run from a directory outside the checkout: its modules are the installed ones and its
    config the one pip put in ``<venv>/share/mip_balance/config``.

    The dependencies are this environment's (a ``.pth`` in the new venv names its
    site-packages; the child processes keep its LD_LIBRARY_PATH for the ROS wheels): a
    full ``pip install '.[venv]'`` fetches rosbags and the ROS 2 wheels from the package
    index, which this machine's local mirror lacks, and took 67-168 s here. The wheel is
    built from a copy of the checkout, so the source tree gets no build/ or egg-info."""
    source = tmp_path / 'source'
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(*NOT_SOURCE))
    env = {k: v for k, v in os.environ.items() if k not in ('PYTHONPATH', 'VIRTUAL_ENV')}
    env.update(ROS_DOMAIN_ID=str(domain_id), MPLBACKEND='Agg')
    pip = [sys.executable, '-m', 'pip']
    _run([*pip, 'wheel', '--quiet', '--no-deps', '--wheel-dir', str(tmp_path / 'wheels'),
          str(source)], tmp_path, env, timeout=300)
    (wheel,) = (tmp_path / 'wheels').glob('mip_balance-*.whl')
    shutil.rmtree(source)                  # nothing may come from the copy
    env_dir = tmp_path / 'venv'
    venv.create(env_dir, with_pip=False)
    python = env_dir / 'bin' / 'python'
    _run([*pip, '--python', str(python), 'install', '--quiet', '--no-deps', '--no-index',
          '--no-compile', str(wheel)], tmp_path, env)
    site = _run([str(python), '-c', 'import sysconfig; print(sysconfig.get_path("purelib"))'],
                tmp_path, env).strip()
    Path(site, 'mip_balance_test_deps.pth').write_text('\n'.join(_site_dirs()) + '\n')

    elsewhere = tmp_path / 'elsewhere'
    elsewhere.mkdir()
    where = _run([str(python), '-c', 'import mip_control.cli.main as m; print(m.__file__)'],
                 elsewhere, env)
    assert Path(where.strip()).is_relative_to(site)
    mip = str(env_dir / 'bin' / 'mip')
    share = env_dir / 'share' / 'mip_balance' / 'config'
    out = _run([mip, 'params'], elsewhere, env)
    assert out.splitlines()[0] == f'mip params: {share / "mip.yaml"}'
    out = _run([mip, 'model', '--linear-only'], elsewhere, env)
    assert f'parameters from {share / "mip.yaml"}' in out.splitlines()[0]
    out = _run([mip, 'run', '--duration', '1', '--no-record'], elsewhere, env)
    summary = {' '.join(line.split()[:2]): line.split()[2]
               for line in out.splitlines() if line.startswith('  sim time')}
    assert summary == {'sim time': '1.0000'}, out
    assert sorted(p.name for p in elsewhere.iterdir()) == []     # --no-record: no runs/
