"""Parameter validation: every kind of bad value stops with one message naming the
parameter and the file; the shipped configs are valid."""
from __future__ import annotations

import math
import re
from pathlib import Path

import pytest
import yaml

from mip_control.config import load_config
from mip_control.models.registry import make_model, model_class, model_names, validate
from mip_control.parameters.files import config_path, read_params_file
from mip_control.parameters.spec import ParameterError

_DELETE = object()


def write_config(tmp_path: Path, changes: dict, base: str = 'mip.yaml') -> Path:
    """Copy a shipped config with ``changes`` ({dotted key: value or _DELETE}) under /**."""
    tree = yaml.safe_load(config_path(base).read_text())
    body = tree['/**']['ros__parameters']
    for key, value in changes.items():
        *parents, leaf = key.split('.')
        node = body
        for part in parents:
            node = node[part]
        if value is _DELETE:
            del node[leaf]
        else:
            node[leaf] = value
    path = tmp_path / f'bad_{base}'
    path.write_text(yaml.safe_dump(tree))
    return path


def load(path: Path):
    return make_model(read_params_file(path), str(path))


def names(path: Path, parameter: str, what: str) -> str:
    """Regex: the file, then the parameter, then the complaint."""
    return f"{re.escape(str(path))}: .*'{re.escape(parameter)}'.*{what}"


# --------------------------------------------------------------------------- shipped

@pytest.mark.parametrize('name, model', [('mip.yaml', 'mip'), ('twsbt.yaml', 'twsbt')])
def test_shipped_configs_validate(name, model):
    flat = read_params_file(config_path(name))
    checked = validate(flat, name)
    assert flat['model'] == model
    schema = model_class(model).PARAMETERS
    assert {s.name for s in schema} | {'model'} == set(checked)
    kinds = {'double': float, 'string': str}
    assert all(isinstance(checked[s.name], kinds[s.kind]) for s in schema)
    assert sum(s.kind == 'double' for s in schema) >= 12
    assert make_model(flat, name).name == model


def test_mip_config_holds_tables_verbatim():
    p = validate(read_params_file(config_path('mip.yaml')))
    assert (p['pendulum.J_P'], p['motor.J_m'], p['pendulum.M_P'], p['gear.K_g']) == \
        (0.36, 0.000635, 9.6, 23.0)
    assert (p['motor.eta_m'], p['gear.eta_g']) == (0.85, 0.80)


def test_integer_is_accepted_as_float(tmp_path):
    path = write_config(tmp_path, {'gear.K_g': 23})
    assert load(path).params['gear.K_g'] == 23.0


def test_optional_B_eq_defaults_to_zero(tmp_path):
    path = write_config(tmp_path, {'motor.B_eq': _DELETE})
    assert load(path).motor.B_eq == 0.0


# --------------------------------------------------------------------------- bad values

def test_missing_key(tmp_path):
    path = write_config(tmp_path, {'pendulum.L': _DELETE})
    with pytest.raises(ParameterError, match=rf"{re.escape(str(path))}: missing parameter "
                                             r"'pendulum\.L'"):
        load(path)


def test_missing_model_key(tmp_path):
    path = write_config(tmp_path, {'model': _DELETE})
    with pytest.raises(ParameterError, match=rf"{re.escape(str(path))}: missing parameter "
                                             r"'model' \(one of mip, twsbt\)"):
        load(path)


def test_string_for_a_float(tmp_path):
    path = write_config(tmp_path, {'pendulum.M_P': 'heavy'})
    with pytest.raises(ParameterError, match=names(path, 'pendulum.M_P',
                                                   r"must be a number, got 'heavy' \(str\)")):
        load(path)


def test_bool_for_a_float(tmp_path):
    path = write_config(tmp_path, {'pendulum.r': True})
    with pytest.raises(ParameterError, match=names(path, 'pendulum.r',
                                                   r'must be a number, got True \(bool\)')):
        load(path)


def test_nan(tmp_path):
    path = write_config(tmp_path, {'pendulum.J_P': math.nan})
    with pytest.raises(ParameterError, match=names(path, 'pendulum.J_P',
                                                   'must be finite, got nan')):
        load(path)


@pytest.mark.parametrize('value', [math.inf, -math.inf])
def test_inf(tmp_path, value):
    path = write_config(tmp_path, {'motor.R_a': value})
    with pytest.raises(ParameterError, match=names(path, 'motor.R_a', 'must be finite')):
        load(path)


@pytest.mark.parametrize('key, value', [
    ('pendulum.M_P', -9.6), ('pendulum.M_W', 0.0),            # masses
    ('pendulum.L', -0.152), ('pendulum.D', 0.0),              # lengths
    ('pendulum.J_P', 0.0), ('pendulum.J_W', -0.0111), ('motor.J_m', 0.0),   # inertias
    ('motor.R_a', 0.0), ('motor.R_a', -0.62),                 # resistance
])
def test_non_positive_physical_value(tmp_path, key, value):
    path = write_config(tmp_path, {key: value})
    with pytest.raises(ParameterError, match=names(path, key, f'must be > 0, got {value:g}')):
        load(path)


def test_zero_radius(tmp_path):
    path = write_config(tmp_path, {'pendulum.r': 0})
    with pytest.raises(ParameterError, match=names(path, 'pendulum.r',
                                                   r'must be > 0, got 0 \(r, wheel radius')):
        load(path)


def test_zero_radius_twsbt(tmp_path):
    path = write_config(tmp_path, {'wheel.r': 0.0}, base='twsbt.yaml')
    with pytest.raises(ParameterError, match=names(path, 'wheel.r', 'must be > 0')):
        load(path)


def test_efficiency_zero(tmp_path):
    path = write_config(tmp_path, {'motor.eta_m': 0.0})
    with pytest.raises(ParameterError, match=names(path, 'motor.eta_m', 'must be > 0')):
        load(path)


def test_efficiency_above_one(tmp_path):
    path = write_config(tmp_path, {'gear.eta_g': 1.2})
    with pytest.raises(ParameterError, match=names(path, 'gear.eta_g',
                                                   r'= 1\.2 is outside \[0, 1\]')):
        load(path)


def test_efficiency_one_is_allowed(tmp_path):
    path = write_config(tmp_path, {'gear.eta_g': 1.0, 'motor.eta_m': 1})
    assert load(path).motor.torque_per_volt == pytest.approx(0.0333 * 23 / 0.62, rel=1e-12)


def test_negative_friction_twsbt(tmp_path):
    path = write_config(tmp_path, {'drive.psi': -1e-4}, base='twsbt.yaml')
    with pytest.raises(ParameterError, match=names(path, 'drive.psi', r'must be >= 0, got')):
        load(path)


def test_unknown_model_name(tmp_path):
    path = write_config(tmp_path, {'model': 'segway'})
    with pytest.raises(ParameterError, match=rf"{re.escape(str(path))}: parameter 'model' = "
                                             r"'segway' is not a known model \(choose one "
                                             r"of mip, twsbt\)"):
        load(path)
    assert model_names() == ('mip', 'twsbt')


def test_reaction_torque_choice(tmp_path):
    path = write_config(tmp_path, {'reaction_torque': 'reversed'})
    with pytest.raises(ParameterError, match=names(path, 'reaction_torque',
                                                   "'reversed' is not one of document, "
                                                   'physical')):
        load(path)
    path = write_config(tmp_path, {'reaction_torque': 1})
    with pytest.raises(ParameterError, match=names(path, 'reaction_torque',
                                                   'must be a string')):
        load(path)


def test_model_name_of_wrong_type(tmp_path):
    path = write_config(tmp_path, {'model': ['mip']})
    with pytest.raises(ParameterError, match=names(path, 'model', '')):
        load(path)


def test_wrong_model_for_the_parameters(tmp_path):
    """A mip file that says model: twsbt lacks the twsbt parameters."""
    path = write_config(tmp_path, {'model': 'twsbt'})
    with pytest.raises(ParameterError, match=rf"{re.escape(str(path))}: missing parameter "
                                             r"'g'"):
        load(path)


# --------------------------------------------------------------------------- files

def test_file_not_found(tmp_path):
    path = tmp_path / 'nope.yaml'
    with pytest.raises(ParameterError, match=rf'{re.escape(str(path))}: cannot read params '
                                             r'file: .*No such file'):
        read_params_file(path)


def test_not_a_mapping(tmp_path):
    path = tmp_path / 'list.yaml'
    path.write_text('- model\n- mip\n')
    with pytest.raises(ParameterError, match=rf'{re.escape(str(path))}: not a ROS 2 params '
                                             r'file \(top level is not a mapping\)'):
        read_params_file(path)


def test_yaml_syntax_error(tmp_path):
    path = tmp_path / 'broken.yaml'
    path.write_text('/**:\n  ros__parameters: {model: mip\n')
    with pytest.raises(ParameterError, match=rf'{re.escape(str(path))}: cannot read params'):
        read_params_file(path)


def test_section_without_ros_parameters(tmp_path):
    path = tmp_path / 'flat.yaml'
    path.write_text('/**:\n  model: mip\n')
    with pytest.raises(ParameterError, match=rf"{re.escape(str(path))}: section '/\*\*' has "
                                             r"no 'ros__parameters'"):
        read_params_file(path)


def test_node_section_merges_over_common(tmp_path):
    path = tmp_path / 'nodes.yaml'
    path.write_text('/**:\n  ros__parameters:\n    a: {b: 1.0}\n    c: 2.0\n'
                    'plant_sim:\n  ros__parameters:\n    c: 3.0\n')
    assert read_params_file(path) == {'a.b': 1.0, 'c': 2.0}
    assert read_params_file(path, 'plant_sim') == {'a.b': 1.0, 'c': 3.0}


# --------------------------------------------------------------------------- overrides

def test_overrides_parse_yaml_and_validate():
    cfg = load_config('mip.yaml', ['pendulum.J_P=0.61', 'motor.J_m=7.195e-6'])
    for node in ('plant_sim', 'balance_controller'):
        p = cfg.node_params(node)
        assert (p['pendulum.J_P'], p['motor.J_m']) == (0.61, 7.195e-6)
    assert load_config('mip.yaml').node_params('plant_sim')['pendulum.J_P'] == 0.36
    with pytest.raises(ParameterError, match=r"--set pendulum\.M_P: parameter 'pendulum\.M_P' "
                                             r'must be > 0'):
        load_config('mip.yaml', ['pendulum.M_P=-1'])


def test_override_without_equals():
    with pytest.raises(ParameterError, match=r"--set: 'pendulum\.J_P' is not KEY=VALUE"):
        load_config('mip.yaml', ['pendulum.J_P'])
