"""Parameter validation: every kind of bad value stops with one message naming the
parameter and the file; the shipped configs are valid."""
from __future__ import annotations

import math
import re
from pathlib import Path

import pytest
import yaml

from mip_control.models.base import make_model
from mip_control.parameters.spec import (MODEL_NAMES, SCHEMAS, ParameterError, apply_overrides,
                                read_params_file, validate)
from mip_control.parameters.paths import config_path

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
    assert {s.name for s in SCHEMAS[model]} == set(checked)
    kinds = {spec.name: spec.kind for spec in SCHEMAS[model]}
    assert all(isinstance(checked[k], kind) for k, kind in kinds.items())
    assert sum(kind is float for kind in kinds.values()) >= 12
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
    with pytest.raises(ParameterError, match=names(path, 'drive.psi', r'outside \[0, inf\]')):
        load(path)


def test_unknown_model_name(tmp_path):
    path = write_config(tmp_path, {'model': 'segway'})
    with pytest.raises(ParameterError, match=rf"{re.escape(str(path))}: parameter 'model' = "
                                             r"'segway' is not a known model \(choose one "
                                             r"of mip, twsbt\)"):
        load(path)
    assert MODEL_NAMES == ('mip', 'twsbt')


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
    flat = read_params_file(config_path('mip.yaml'))
    out = apply_overrides(flat, ['pendulum.J_P=0.61', 'motor.J_m=7.195e-6'])
    assert (out['pendulum.J_P'], out['motor.J_m']) == (0.61, 7.195e-6)
    assert flat['pendulum.J_P'] == 0.36                    # the input is not modified
    with pytest.raises(ParameterError, match=r"--set: parameter 'pendulum\.M_P' must be > 0"):
        validate(apply_overrides(flat, ['pendulum.M_P=-1']), '--set')


def test_override_without_equals():
    with pytest.raises(ParameterError, match=r"--set: 'pendulum\.J_P' is not KEY=VALUE"):
        apply_overrides({}, ['pendulum.J_P'])
