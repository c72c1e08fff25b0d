"""A params file is read as the nodes read it: what no node of mip_balance would read is
refused with the nearest names (rclpy would ignore it and leave the node on its default),
by every ``mip`` command and by every node executable at start-up; a section of another
package's node in a shared file is left to it with one warning line."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mip_control.cli.main import main
from mip_control.config import BUILTIN_PARAMETERS, check_sections, load_config
from mip_control.parameters.files import config_path, params_file_sections
from mip_control.parameters.spec import ParameterError

MIP = config_path('mip.yaml').read_text()
TWSBT = config_path('twsbt.yaml').read_text()


def _file(tmp_path, text, name='bad.yaml') -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _misspelled_section(tmp_path):
    assert '/**/balance_controller:' in MIP
    return _file(tmp_path, MIP.replace('/**/balance_controller:', '/**/balance_controler:'),
                 'section.yaml')


def _misspelled_key(tmp_path):
    assert '    max_lean: 0.145' in MIP
    return _file(tmp_path, MIP.replace('    max_lean: 0.145', '    max_lean_angl: 0.145'),
                 'key.yaml')


def _refused(capsys, *argv) -> str:
    assert main(list(argv)) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and err.startswith('mip: error: '), err
    return err


def test_a_file_that_is_not_yaml_is_one_line_naming_where(tmp_path, capsys):
    bad = _file(tmp_path, MIP.replace('      r: 0.093', '      r: [0.093', 1), 'broken.yaml')
    err = _refused(capsys, 'params', '--config', str(bad))
    assert f'{bad}: cannot read params file:' in err
    line = 1 + next(k for k, x in enumerate(MIP.splitlines()) if x.startswith('      r: '))
    assert f'line {line}' in err          # where the unclosed sequence begins


def test_a_misspelled_section_is_refused_with_the_nodes_name(tmp_path, capsys):
    bad = _misspelled_section(tmp_path)
    err = _refused(capsys, 'params', '--config', str(bad))
    assert "section 'balance_controler' names no node of mip_balance" in err
    assert 'did you mean balance_controller?' in err


def test_a_misspelled_key_is_refused_with_the_nearest_names(tmp_path, capsys):
    bad = _misspelled_key(tmp_path)
    err = _refused(capsys, 'model', '--config', str(bad), '--linear-only')
    assert "unknown parameter 'max_lean_angl' in section 'balance_controller'" in err
    assert 'did you mean max_lean' in err


def test_mip_run_refuses_it_before_anything_starts(tmp_path, capsys):
    start = time.monotonic()
    err = _refused(capsys, 'run', '--config', str(_misspelled_key(tmp_path)), '--duration',
                   '1', '--no-record')
    assert 'max_lean_angl' in err and time.monotonic() - start < 5.0


def test_a_shared_key_no_node_declares_is_refused(tmp_path, capsys):
    bad = _file(tmp_path, MIP.replace('    sensor_rate: 200.0', '    sensor_rat: 200.0'))
    err = _refused(capsys, 'params', '--config', str(bad))
    assert "unknown parameter 'sensor_rat' under '/**'" in err and 'sensor_rate' in err


def test_the_physical_parameters_are_those_of_the_model_the_node_reads(tmp_path, capsys):
    # a mip parameter in the transporter's file: twsbt would ignore it
    assert TWSBT.count('/**:\n  ros__parameters:\n') == 1
    bad = _file(tmp_path, TWSBT.replace('/**:\n  ros__parameters:\n',
                                        '/**:\n  ros__parameters:\n    pendulum.M_P: 9.6\n'))
    err = _refused(capsys, 'params', '--config', str(bad))
    assert "'pendulum.M_P' is a parameter of model 'mip'" in err
    # ... and under a node's own section
    bad = _file(tmp_path, MIP + '/**/plant_sim:\n  ros__parameters:\n    rider:\n'
                '      m_P: 80.0\n', 'node.yaml')
    err = _refused(capsys, 'params', '--config', str(bad))
    assert "unknown parameter 'rider.m_P' in section 'plant_sim'" in err
    assert "is a parameter of model 'twsbt'" in err


def test_a_node_that_reads_another_model_declares_that_models_parameters():
    """The estimator reads twsbt while the others read mip: the twsbt keys of its section
    are its own, a twsbt key under /** is its; without it, nobody's."""
    mixed = {'/**': {'model': 'mip', 'pendulum.M_P': 9.6, 'wheel.r': 0.1},
             'state_estimator': {'model': 'twsbt', 'rider.m_P': 80.0}}
    assert check_sections(mixed, 'mixed') == []
    for sections in ({'/**': {'model': 'mip'}, 'state_estimator': {'rider.m_P': 80.0}},
                     {'/**': {'model': 'mip', 'wheel.r': 0.1}}):
        with pytest.raises(ParameterError, match="is a parameter of model 'twsbt'"):
            check_sections(sections, 'one model')


def test_rclpys_own_parameters_are_accepted_everywhere(tmp_path):
    text = MIP + ''.join(f'/**/{node}:\n  ros__parameters:\n'
                         + ''.join(f'    {p}: false\n' for p in BUILTIN_PARAMETERS)
                         for node in ('mip_view', 'mip_teleop'))
    assert load_config(_file(tmp_path, text)).path.name == 'bad.yaml'


def test_the_builtin_names_are_what_rclpy_declares(ros_context):
    from rclpy.node import Node
    node = Node('builtins', context=ros_context)
    try:
        assert sorted(node._parameters) == sorted(BUILTIN_PARAMETERS)
    finally:
        node.destroy_node()


@pytest.mark.parametrize('section', ['/**/teleop_twist_keyboard', 'controller_manager'])
def test_another_packages_node_in_a_shared_file_is_one_warning(tmp_path, capsys, section):
    """Far from every name of ours (the cutoff: controller_manager is 0.61 from
    balance_controller), so not a misspelling: left to its node."""
    shared = _file(tmp_path, MIP + f'{section}:\n  ros__parameters:\n    speed: 0.5\n')
    assert main(['params', '--config', str(shared)]) == 0
    out = capsys.readouterr()
    bare = section.rsplit('/', 1)[-1]
    assert out.err == (f"mip: warning: {shared}: section '{bare}' names no node of "
                       "mip_balance: left to that node (another package's)\n")
    assert 'plant_sim:' in out.out


def test_a_wildcard_section_is_every_nodes(tmp_path):
    assert 'stamp_tolerance' not in MIP
    path = _file(tmp_path, MIP + '/**/*:\n  ros__parameters:\n    stamp_tolerance: 2.0\n')
    assert params_file_sections(path)['/**']['stamp_tolerance'] == 2.0
    assert load_config(path).node_params('state_estimator')['stamp_tolerance'] == 2.0
    with pytest.raises(ParameterError, match="'sed' under '/\\*\\*'.*did you mean seed"):
        check_sections(params_file_sections(
            _file(tmp_path, MIP + '/*:\n  ros__parameters:\n    sed: 7\n', 'b.yaml')), 'b')


def _node(exe: str, params: Path, domain_id: int, tmp_path) -> subprocess.Popen:
    env = {**os.environ, 'ROS_DOMAIN_ID': str(domain_id)}
    return subprocess.Popen([str(Path(sys.executable).parent / exe), '--ros-args',
                             '--params-file', str(params)], env=env, cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.slow
@pytest.mark.parametrize('exe', ['balance_controller', 'plant_sim'])
def test_a_node_started_directly_refuses_them_in_one_line(tmp_path, domain_id, exe):
    for bad, words in ((_misspelled_key(tmp_path), 'max_lean_angl'),
                       (_misspelled_section(tmp_path), 'balance_controler')):
        proc = _node(exe, bad, domain_id, tmp_path)
        out, err = proc.communicate(timeout=30)
        assert proc.returncode == 2, (out, err)
        assert err.count('\n') == 1 and err.startswith('error: ') and words in err, err


@pytest.mark.slow
def test_a_node_started_directly_warns_once_and_runs(tmp_path, domain_id, ros_context):
    from rclpy.node import Node
    shared = _file(tmp_path, MIP + '/**/teleop_twist_keyboard:\n  ros__parameters:\n'
                   '    speed: 0.5\n')
    proc = _node('steering_controller', shared, domain_id, tmp_path)
    probe = Node('probe', context=ros_context)
    try:
        line = proc.stderr.readline()         # printed before rclpy starts
        assert line == (f"warning: {shared}: section 'teleop_twist_keyboard' names no node "
                        "of mip_balance: left to that node (another package's)\n")
        deadline = time.monotonic() + 20.0    # then the node joins the graph
        while 'steering_controller' not in probe.get_node_names():
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
    finally:
        probe.destroy_node()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0 and 'error' not in err, err
