"""The model registry: ``model: NAME`` in a params file -> a :class:`PlantModel` (no rclpy).

Every module of :mod:`mip_control.models` that defines a subclass of
:class:`~mip_control.models.base.PlantModel` with a ``name`` is a model; nothing else
has to be edited to add one. A third robot is one new module (its equations, its
``PARAMETERS``) plus a params file with ``model: <name>`` (``docs/layout.md``, "Adding a model").
"""
from __future__ import annotations

import importlib
import pkgutil
from functools import lru_cache
from typing import Any, Mapping

from mip_control.models.base import PlantModel
from mip_control.parameters.spec import REQUIRED, ParameterError, ParamSpec, coerce
from mip_control.parameters.tables import MODEL

__all__ = ['model_classes', 'model_names', 'model_class', 'model_parameters',
           'validate', 'make_model']

# modules of mip_control.models that hold no model (imported anyway, but skipped fast)
_NOT_MODELS = {'base', 'registry'}


@lru_cache(maxsize=1)
def model_classes() -> dict[str, type[PlantModel]]:
    """``{name: class}`` of every model found in the package, in module order."""
    import mip_control.models as package
    found: dict[str, type[PlantModel]] = {}
    for info in sorted(pkgutil.iter_modules(package.__path__), key=lambda i: i.name):
        if info.name in _NOT_MODELS or info.name.startswith('_'):
            continue
        module = importlib.import_module(f'{package.__name__}.{info.name}')
        for obj in vars(module).values():
            if (isinstance(obj, type) and issubclass(obj, PlantModel) and obj is not PlantModel
                    and obj.__module__ == module.__name__ and getattr(obj, 'name', None)):
                if obj.name in found:
                    raise RuntimeError(f'model name {obj.name!r} defined twice '
                                       f'({found[obj.name].__module__}, {module.__name__})')
                found[obj.name] = obj
    return found


def model_names() -> tuple[str, ...]:
    """Names a params file may give as ``model``."""
    return tuple(model_classes())


def model_class(name: Any, source: str = 'parameters') -> type[PlantModel]:
    """The class of model ``name``; :class:`ParameterError` naming ``source`` if unknown."""
    classes = model_classes()
    if not isinstance(name, str) or name not in classes:
        raise ParameterError(f"{source}: parameter 'model' = {name!r} is not a known model "
                             f"(choose one of {', '.join(classes)})")
    return classes[name]


def model_parameters(name: str) -> tuple[ParamSpec, ...]:
    """``model`` followed by the physical parameters of model ``name``."""
    return (MODEL,) + tuple(model_class(name).PARAMETERS)


def validate(params: Mapping[str, Any], source: str = 'parameters') -> dict[str, Any]:
    """Check the robot description in ``params`` (flat, dotted names).

    Returns ``model`` and the selected model's physical parameters, converted to their
    declared types (defaults filled in); other keys are ignored.

    Raises
    ------
    ParameterError
        One message naming the first missing or bad parameter and ``source``.
    """
    if 'model' not in params:
        raise ParameterError(f"{source}: missing parameter 'model' "
                             f"(one of {', '.join(model_names())})")
    cls = model_class(params['model'], source)
    out: dict[str, Any] = {'model': cls.name}
    for spec in cls.PARAMETERS:
        if spec.name in params and params[spec.name] is not None:
            out[spec.name] = coerce(spec, params[spec.name], source)
        elif spec.default is REQUIRED:
            raise ParameterError(f"{source}: missing parameter '{spec.name}' "
                                 f'({spec.description})')
        else:
            out[spec.name] = spec.default
    return out


def make_model(params: Mapping[str, Any], source: str = 'parameters') -> PlantModel:
    """Validate ``params`` and build the model named by ``params['model']``.

    Raises
    ------
    ParameterError
        A missing or bad parameter, or an unknown model name, naming ``source``.
    """
    checked = validate(params, source)
    return model_class(checked['model'])(checked)
