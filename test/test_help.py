"""``--help`` says what the user can act on: the defaults as the code applies them, pages
the user has (no file outside the package), and a usage for every node executable."""
from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import pytest

from mip_control.cli.main import build_parser

NODES = ('plant_sim', 'state_estimator', 'balance_controller', 'steering_controller')


def _helps(parser: argparse.ArgumentParser, name: str = 'mip'):
    """``(name, help text)`` of a parser and of every subcommand under it."""
    yield name, parser.format_help()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub, p in action.choices.items():
                yield from _helps(p, f'{name} {sub}')


def test_no_help_cites_a_file_the_user_does_not_have():
    texts = dict(_helps(build_parser()))
    assert 'mip sweep roa' in texts and 'mip record' in texts
    assert not [n for n, t in texts.items() if 'SPEC' in t]
    assert 'docs/interface.md' in ' '.join(texts['mip record'].split())


def test_run_rtf_default_is_the_one_each_mode_gets():
    text = ' '.join(dict(_helps(build_parser()))['mip run'].split())
    assert '(default: 0 with --lockstep, 1 with --no-lockstep' in text


@pytest.mark.parametrize('exe', NODES)
@pytest.mark.parametrize('flag', ['--help', '-h'])
def test_a_node_executable_prints_its_usage(exe, flag):
    result = subprocess.run([str(Path(sys.executable).parent / exe), flag],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and result.stderr == '', result.stderr
    out = result.stdout
    assert out.startswith(f'usage: {exe} [-h] [--ros-args [--params-file FILE]')
    assert f'{exe} (mip_balance): ' in out
    assert 'docs/parameters.md' in out and 'subscribes:' in out and 'publishes:' in out
    own = {'plant_sim': 'joint_states (sensor_msgs/JointState)',
           'state_estimator': 'odom (nav_msgs/Odometry)',
           'balance_controller': 'wheel_cmd (sensor_msgs/JointState)',
           'steering_controller': 'steering_cmd (sensor_msgs/JointState)'}[exe]
    published = out.split('publishes:')[1].split('\n\n')[0]
    assert own in published


def test_mip_help_does_not_import_python_control():
    """Every ``mip`` process builds the whole parser: python-control (with matplotlib)
    takes about a second to import, so it waits for the subcommand that needs it."""
    code = ('import sys\nfrom mip_control.cli.main import main\ntry:\n    main(["--help"])\n'
            'except SystemExit:\n    pass\n'
            'print(sorted(m for m in ("control", "matplotlib", "rclpy") if m in sys.modules))')
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().splitlines()[-1] == '[]'
