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


SMALL = 64
"""Up to this many entries :func:`matvec` sums on Python floats (the same bits, faster for
the 3 x 4 and 4 x 3 products of a control step)."""


def matvec(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``M @ v`` summed column by column in a fixed order, without BLAS.

    ``out = M[:, 0] v_0 + M[:, 1] v_1 + ...`` left to right. BLAS kernels pick their
    summation order (and fused multiply-adds) by CPU; this order is the one the generated
    C (``auv-lmpc codegen``) uses, so both give the same bits.

    Examples
    --------
    >>> matvec(np.array([[1.0, 2.0], [3.0, 4.0]]), np.array([1.0, -1.0])).tolist()
    [-1.0, -1.0]
    """
    M = np.asarray(M, dtype=float)
    v = np.asarray(v, dtype=float)
    if M.size <= SMALL:
        # The same products and sums in the same order on Python floats (IEEE doubles, as
        # NumPy's elementwise operations): the same bits, without a NumPy call per column.
        x = v.tolist()
        rows = []
        for row in M.tolist():
            acc = row[0] * x[0]
            for j in range(1, len(x)):
                acc = acc + row[j] * x[j]
            rows.append(acc)
        return np.array(rows)
    out = M[:, 0] * v[0]
    for j in range(1, M.shape[1]):
        out = out + M[:, j] * v[j]
    return out


def dot(a: np.ndarray, b: np.ndarray) -> float:
    """``a . b`` summed left to right in a fixed order (see :func:`matvec`).

    Examples
    --------
    >>> dot(np.array([1.0, 2.0]), np.array([3.0, 4.0]))
    11.0
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    products = (a * b).tolist()
    r = products[0]
    for term in products[1:]:
        r = r + term
    return float(r)
