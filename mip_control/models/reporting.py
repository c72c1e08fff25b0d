"""Small helpers shared by the model reports: JSON conversion and text layout (no rclpy).

Used by ``mip model`` (:mod:`mip_control.analysis.model_report`) and by the models' own report
hooks (:meth:`mip_control.models.base.PlantModel.document_report`).
"""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

__all__ = ['mat', 'sorted_eig', 'eig_list', 'match_values', 'compare_values', 'jsonable',
           'fmt', 'fmt_complex', 'matrix_lines', 'eig_line']


def mat(a) -> list:
    """A matrix as nested lists of floats (JSON)."""
    return np.asarray(a, float).tolist()


def sorted_eig(values) -> np.ndarray:
    """Eigenvalues sorted by real part, then imaginary part (descending)."""
    ev = np.asarray(values, complex).ravel()
    return ev[np.lexsort((-ev.imag, -ev.real))]


def eig_list(values) -> list[list[float]]:
    """Eigenvalues as ``[[re, im], ...]`` sorted by real part, then imaginary part."""
    return [[float(v.real), float(v.imag)] for v in sorted_eig(values)]


def match_values(printed: Sequence, computed: Sequence) -> list[complex]:
    """For each printed eigenvalue, the nearest not yet used computed one."""
    left = [complex(c) for c in computed]
    out = []
    for p in printed:
        k = int(np.argmin([abs(c - complex(p)) for c in left]))
        out.append(left.pop(k))
    return out


def compare_values(printed: Sequence, computed: Sequence) -> list[dict]:
    rows = []
    for p, c in zip(printed, match_values(printed, computed)):
        p = complex(p)
        err = abs(c - p)
        rows.append({'printed': [p.real, p.imag], 'computed': [c.real, c.imag],
                     'abs_error': err,
                     'relative_error': err / abs(p) if p != 0 else None})
    return rows


def jsonable(obj):
    """Numpy scalars and arrays, complex numbers and tuples as JSON types."""
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj)
    if isinstance(obj, complex):
        return [obj.real, obj.imag]
    return obj


def fmt(v: float) -> str:
    """Four significant digits."""
    return f'{v:.4g}'


def fmt_complex(pair, digits: int = 4) -> str:
    """``[re, im]`` as ``a+bj`` (``a`` when real)."""
    re_, im = pair
    if abs(im) < 1e-12:
        return f'{re_:.{digits}g}'
    return f'{re_:.{digits}g}{"+" if im >= 0 else "-"}{abs(im):.{digits}g}j'


def matrix_lines(name: str, M, indent: str = '  ') -> list[str]:
    """A matrix as aligned text lines, ``name = [ ... ]``."""
    M = np.asarray(M, float)
    cells = [[fmt(0.0 if abs(v) < 1e-13 else v) for v in row] for row in M]
    width = max(len(c) for row in cells for c in row)
    lines = []
    pad = len(name) + 3
    for i, row in enumerate(cells):
        label = f'{name} = ' if i == 0 else ''
        lines.append(f'{indent}{label:<{pad}}[ ' + '  '.join(c.rjust(width) for c in row) + ' ]')
    return lines


def eig_line(values) -> str:
    """Eigenvalues ``[[re, im], ...]`` on one line."""
    return ', '.join(fmt_complex(v) for v in values)
