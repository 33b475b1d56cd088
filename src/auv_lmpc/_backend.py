"""Elementary operations that work on NumPy arrays and CasADi symbols alike.

The vehicle model, the references and the auxiliary laws are written once with these
helpers, so that the same expression feeds the NumPy plant and the CasADi predictor.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import casadi as ca
import numpy as np

_CASADI_TYPES = (ca.SX, ca.MX, ca.DM)

_NUMPY_OPS = SimpleNamespace(
    cos=np.cos,
    sin=np.sin,
    tanh=np.tanh,
    fabs=np.abs,
    sqrt=np.sqrt,
    log=np.log,
    atan2=np.arctan2,
    stack=lambda items: np.array(items, dtype=float).reshape(-1),
    matrix=lambda rows: np.array(rows, dtype=float),
    const=lambda a: np.asarray(a, dtype=float),
    dot=lambda a, b: float(np.dot(a, b)),
    is_symbolic=False,
)

_CASADI_OPS = SimpleNamespace(
    cos=ca.cos,
    sin=ca.sin,
    tanh=ca.tanh,
    fabs=ca.fabs,
    sqrt=ca.sqrt,
    log=ca.log,
    atan2=ca.atan2,
    stack=lambda items: ca.vertcat(*items),
    matrix=lambda rows: ca.vertcat(*[ca.horzcat(*row) for row in rows]),
    const=lambda a: ca.DM(np.asarray(a, dtype=float)),
    dot=ca.dot,
    is_symbolic=True,
)


def ops_for(*values: Any) -> SimpleNamespace:
    """Return the operation namespace for the given values.

    CasADi operations are chosen if any value is a CasADi type, NumPy otherwise.
    """
    if any(isinstance(v, _CASADI_TYPES) for v in values):
        return _CASADI_OPS
    return _NUMPY_OPS


def components(x: Any, n: int) -> list[Any]:
    """Split a length-``n`` vector (NumPy or CasADi) into a list of scalars."""
    if isinstance(x, _CASADI_TYPES):
        return [x[i] for i in range(n)]
    arr = np.asarray(x, dtype=float).reshape(-1)
    if arr.size != n:
        raise ValueError(f"expected a vector of length {n}, got shape {np.shape(x)}")
    return [arr[i] for i in range(n)]
