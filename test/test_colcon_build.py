"""colcon builds mip_balance into the layout that `ros2 run` and `ros2 pkg prefix` expect."""

from __future__ import annotations

import configparser
import json
import os
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

PACKAGE = 'mip_balance'

# executable -> entry point, as in setup.py's console_scripts
EXECUTABLES = {
    'plant_sim': 'mip_sim.plant_sim:main',
    'state_estimator': 'mip_control.ros.state_estimator_node:main',
    'balance_controller': 'mip_control.ros.balance_controller_node:main',
    'steering_controller': 'mip_control.ros.steering_controller_node:main',
    'mip': 'mip_control.cli.main:main',
}

# What colcon and setuptools could leave in a source tree.
BUILD_LITTER = ('build', 'install', 'log')

pytestmark = pytest.mark.slow

BUILD_TIMEOUT_S = 55.0


def _litter(repo: Path) -> set[str]:
    found = {name for name in BUILD_LITTER if (repo / name).exists()}
    found |= {str(p.relative_to(repo)) for p in repo.glob('*.egg-info')}
    found |= {str(p.relative_to(repo)) for p in repo.glob('*/*.egg-info')}
    return found


@pytest.fixture(scope='module')
def colcon_build(tmp_path_factory):
    """Run `colcon build` on this package only, entirely outside the source tree."""
    repo = Path(__file__).resolve().parents[1]
    work = tmp_path_factory.mktemp('colcon')
    colcon = Path(sys.executable).parent / 'colcon'
    assert colcon.exists(), (
        f'{colcon} not found: colcon-core and colcon-ros come with the test '
        "extra (pip install -e '.[venv,test]', or ./dev.sh setup)")

    env = dict(os.environ)
    # No user-level colcon defaults or mixins (e.g. a symlink-install default).
    env['COLCON_HOME'] = str(work / 'colcon_home')
    env.pop('COLCON_DEFAULTS_FILE', None)

    litter_before = _litter(repo)
    cmd = [
        str(colcon), '--log-base', str(work / 'log'),
        'build',
        # --paths (not --base-paths): exactly this package, without crawling
        # into .venv, whose share/ holds the package.xml of every ROS wheel.
        '--paths', str(repo),
        '--build-base', str(work / 'build'),
        '--install-base', str(work / 'install'),
        '--event-handlers', 'console_direct-',
    ]
    start = time.monotonic()
    result = subprocess.run(
        cmd, cwd=work, env=env, capture_output=True, text=True,
        timeout=BUILD_TIMEOUT_S)
    elapsed = time.monotonic() - start
    assert result.returncode == 0, (
        f'colcon build failed ({result.returncode}):\n'
        f'{result.stdout}\n{result.stderr}')
    assert elapsed < BUILD_TIMEOUT_S
    return {
        'repo': repo,
        'work': work,
        'prefix': work / 'install' / PACKAGE,
        'litter_before': litter_before,
        'output': result.stdout + result.stderr,
    }


def _site_packages(prefix: Path) -> Path:
    found = sorted(prefix.glob('lib/python3*/site-packages'))
    assert len(found) == 1, f'expected one site-packages under {prefix}: {found}'
    return found[0]


def _installed_entry_points(prefix: Path) -> dict[str, str]:
    site = _site_packages(prefix)
    files = sorted(site.glob(f'{PACKAGE}-*.egg-info/entry_points.txt'))
    files += sorted(site.glob(f'{PACKAGE}-*.dist-info/entry_points.txt'))
    assert files, f'no installed entry_points.txt for {PACKAGE} in {site}'
    parser = configparser.ConfigParser()
    parser.optionxform = str
    parser.read(files[0], encoding='utf-8')
    return dict(parser['console_scripts'])


def test_source_tree_left_clean(colcon_build):
    assert _litter(colcon_build['repo']) == colcon_build['litter_before']


@pytest.mark.parametrize('exe', sorted(EXECUTABLES))
def test_executable_where_ros2_run_looks(colcon_build, exe):
    prefix = colcon_build['prefix']
    script = prefix / 'lib' / PACKAGE / exe
    assert script.is_file(), f'{script} missing; colcon output:\n{colcon_build["output"]}'
    assert os.access(script, os.X_OK), f'{script} is not executable'

    text = script.read_text(encoding='utf-8')
    shebang = text.splitlines()[0]
    assert shebang.startswith('#!')
    assert Path(shebang[2:].split()[0]).exists(), shebang

    module, func = EXECUTABLES[exe].split(':')
    if f'from {module} import {func}' in text:
        return  # a direct wrapper (newer setuptools)
    # setuptools' easy_install-style wrapper: it looks the entry point up by
    # name in the installed metadata, so check the name and the metadata.
    assert f"'console_scripts', '{exe}'" in text, text
    assert _installed_entry_points(prefix).get(exe) == EXECUTABLES[exe]


def test_ament_index_marker(colcon_build):
    marker = (colcon_build['prefix'] / 'share' / 'ament_index' / 'resource_index'
              / 'packages' / PACKAGE)
    assert marker.is_file()


def test_package_xml_installed(colcon_build):
    package_xml = colcon_build['prefix'] / 'share' / PACKAGE / 'package.xml'
    root = ET.parse(package_xml).getroot()
    assert root.tag == 'package'
    assert root.get('format') == '3'
    assert root.findtext('name') == PACKAGE
    assert root.findtext('export/build_type') == 'ament_python'


@pytest.mark.parametrize('name', ['mip.yaml', 'twsbt.yaml'])
def test_config_installed(colcon_build, name):
    installed = colcon_build['prefix'] / 'share' / PACKAGE / 'config' / name
    assert installed.is_file(), f'{installed} missing'


def test_every_source_config_installed(colcon_build):
    config = colcon_build['prefix'] / 'share' / PACKAGE / 'config'
    for source in (colcon_build['repo'] / 'config').glob('*.yaml'):
        assert (config / source.name).is_file(), source.name


def test_config_path_resolves_installed_copy(colcon_build):
    prefix = colcon_build['prefix']
    env = dict(os.environ)
    env['PYTHONPATH'] = str(_site_packages(prefix))
    env['AMENT_PREFIX_PATH'] = str(prefix)
    code = (
        'import json, mip_control.parameters.files as p; '
        "print(json.dumps({'module': p.__file__, "
        "'config': str(p.config_path('mip.yaml'))}))"
    )
    result = subprocess.run(
        [sys.executable, '-c', code], cwd=colcon_build['work'], env=env,
        capture_output=True, text=True, timeout=30)
    assert result.returncode == 0, result.stderr
    found = json.loads(result.stdout.strip().splitlines()[-1])
    assert Path(found['module']).is_relative_to(prefix), found['module']
    assert Path(found['config']) == prefix / 'share' / PACKAGE / 'config' / 'mip.yaml'


def test_sourced_install_runs_from_anywhere(colcon_build, tmp_path):
    """The README's flow on a PyPI-only colcon (colcon-core and colcon-ros, the test
    extra): it writes install/setup.sh, not setup.bash (colcon-bash, in
    colcon-common-extensions); sourced, the installed `mip` (lib/mip_balance/mip, what
    `ros2 run mip_balance mip` starts) finds the installed config from any directory, and
    a node executable prints its usage."""
    setup = colcon_build['work'] / 'install' / 'setup.sh'
    assert setup.is_file()
    lib = colcon_build['prefix'] / 'lib' / PACKAGE
    env = {k: v for k, v in os.environ.items()
           if k not in ('PYTHONPATH', 'AMENT_PREFIX_PATH', 'COLCON_PREFIX_PATH')}
    result = subprocess.run(
        ['sh', '-c', f'. "{setup}" && "{lib}/mip" params && "{lib}/plant_sim" --help'],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    config = colcon_build['prefix'] / 'share' / PACKAGE / 'config' / 'mip.yaml'
    assert result.stdout.splitlines()[0] == f'mip params: {config}'
    assert 'usage: plant_sim [-h] [--ros-args [--params-file FILE]' in result.stdout
