"""Interval evaluation of CasADi SX functions of one variable.

:func:`enclose` evaluates a scalar-input :class:`casadi.Function` (built from SX) on
intervals ``[lo, hi]`` of its input, instruction by instruction, with interval
arithmetic: the result brackets every value the function takes on the interval. A pole
(a division by an interval holding 0, ``tan`` across an odd multiple of pi/2) gives an
unbounded bracket, a domain error (``log``/``sqrt`` of an interval reaching below 0,
``asin`` beyond 1) a NaN one. This is how a singularity *between* sample points is
found: :func:`first_singularity` brackets a function on a partition of a time span and
bisects every non-finite bracket; a true singularity stays non-finite down to a width of
nanoseconds, while the over-estimation of interval arithmetic shrinks with the width.

Examples
--------
>>> import casadi as ca
>>> t = ca.SX.sym("t")
>>> f = ca.Function("f", [t], [1 / (t - 1.005)])
>>> lo, hi = enclose(f, np.array([0.0, 1.0]), np.array([1.0, 1.01]))
>>> bool(np.isfinite(lo[0, 0]) and np.isfinite(hi[0, 0])), bool(np.isfinite(hi[0, 1]))
(True, False)
>>> a, b = first_singularity(f, 0.0, 40.0)
>>> bool(a <= 1.005 <= b), b - a < 1e-8
(True, True)
"""

from __future__ import annotations

from collections.abc import Callable

import casadi as ca
import numpy as np

Bracket = tuple[np.ndarray, np.ndarray]


class UnsupportedOperationError(ValueError):
    """The function uses an operation this module has no interval rule for."""


def _mul(a: Bracket, b: Bracket) -> Bracket:
    if b[0] is b[1]:  # a constant factor (the CONST rule shares one array)
        a, b = b, a
    with np.errstate(invalid="ignore"):
        if a[0] is a[1]:
            p, q = a[0] * b[0], a[0] * b[1]
            lo, hi = np.minimum(p, q), np.maximum(p, q)
        else:
            p1, p2, p3, p4 = a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1]
            lo = np.minimum(np.minimum(p1, p2), np.minimum(p3, p4))
            hi = np.maximum(np.maximum(p1, p2), np.maximum(p3, p4))
    nan = np.isnan(lo)
    if nan.any():
        # 0 * inf: the bracket holds an unbounded factor, the product is unbounded
        bad = nan & ~(np.isnan(a[0]) | np.isnan(a[1]) | np.isnan(b[0]) | np.isnan(b[1]))
        lo, hi = np.where(bad, -np.inf, lo), np.where(bad, np.inf, hi)
    return lo, hi


def _inv(a: Bracket) -> Bracket:
    straddles = (a[0] <= 0.0) & (a[1] >= 0.0)
    with np.errstate(divide="ignore"):
        lo, hi = 1.0 / a[1], 1.0 / a[0]
    return np.where(straddles, -np.inf, lo), np.where(straddles, np.inf, hi)


def _monotone(fun: Callable[[np.ndarray], np.ndarray], a: Bracket, increasing: bool) -> Bracket:
    with np.errstate(all="ignore"):
        lo, hi = fun(a[0]), fun(a[1])
    return (lo, hi) if increasing else (hi, lo)


def _even(a: Bracket, fun: Callable[[np.ndarray], np.ndarray]) -> Bracket:
    """An even function increasing on ``x >= 0`` (``x**2``, ``cosh``)."""
    with np.errstate(all="ignore"):
        fa, fb = fun(a[0]), fun(a[1])
    lo = np.where(a[0] >= 0, fa, np.where(a[1] <= 0, fb, fun(np.zeros_like(fa))))
    hi = np.where(a[0] >= 0, fb, np.where(a[1] <= 0, fa, np.maximum(fa, fb)))
    return lo, hi


def _domain(a: Bracket, lo_ok: float, hi_ok: float) -> np.ndarray:
    """Where the bracket leaves the domain ``[lo_ok, hi_ok]``."""
    return (a[0] < lo_ok) | (a[1] > hi_ok)


def _nan_where(mask: np.ndarray, b: Bracket) -> Bracket:
    return np.where(mask, np.nan, b[0]), np.where(mask, np.nan, b[1])


def _sin(a: Bracket, shift: float) -> Bracket:
    """``sin(x + shift)`` on brackets (``shift = pi/2`` gives ``cos``)."""
    x0, x1 = a[0] + shift, a[1] + shift
    with np.errstate(all="ignore"):
        s0, s1 = np.sin(x0), np.sin(x1)
        # a maximum at pi/2 + 2 k pi, a minimum at -pi/2 + 2 k pi inside the bracket?
        has_max = np.floor((x1 - np.pi / 2) / (2 * np.pi)) > np.floor(
            (x0 - np.pi / 2) / (2 * np.pi)
        )
        has_min = np.floor((x1 + np.pi / 2) / (2 * np.pi)) > np.floor(
            (x0 + np.pi / 2) / (2 * np.pi)
        )
    lo = np.where(has_min, -1.0, np.minimum(s0, s1))
    hi = np.where(has_max, 1.0, np.maximum(s0, s1))
    wide = ~np.isfinite(x0) | ~np.isfinite(x1)
    return np.where(wide, np.nan, lo), np.where(wide, np.nan, hi)


def _tan(a: Bracket) -> Bracket:
    with np.errstate(all="ignore"):
        k0 = np.floor((a[0] - np.pi / 2) / np.pi)
        k1 = np.floor((a[1] - np.pi / 2) / np.pi)
        lo, hi = np.tan(a[0]), np.tan(a[1])
    pole = (k1 > k0) | ~np.isfinite(k0) | ~np.isfinite(k1)
    return np.where(pole, -np.inf, lo), np.where(pole, np.inf, hi)


def _constpow(a: Bracket, c: Bracket) -> Bracket:
    """``x ** c`` for a constant exponent ``c`` (one value per bracket)."""
    e = c[0]
    integer = np.isfinite(e) & (e == np.round(e))
    even = integer & (np.mod(e, 2) == 0)
    with np.errstate(all="ignore"):
        pa, pb = np.power(a[0], e), np.power(a[1], e)
        zero = np.power(np.zeros_like(e), e)
    touches = (a[0] <= 0) & (a[1] >= 0)
    lo = np.minimum(pa, pb)
    hi = np.maximum(pa, pb)
    # even integer power: minimum 0 (or at the bracket end nearer 0) where the bracket holds 0
    lo = np.where(even & touches & (e > 0), zero, lo)
    hi = np.where(even & touches & (e > 0), np.maximum(pa, pb), hi)
    # negative power of a bracket holding 0: unbounded
    pole = touches & (e < 0)
    lo, hi = np.where(pole, -np.inf, lo), np.where(pole, np.inf, hi)
    # non-integer power of a bracket reaching below 0: undefined
    undefined = ~integer & (a[0] < 0)
    return _nan_where(undefined, (lo, hi))


def _pow(a: Bracket, b: Bracket) -> Bracket:
    """``x ** y`` with both varying: ``exp(y log x)``, defined for ``x > 0``."""
    log_a = _nan_where(a[0] <= 0, _monotone(np.log, a, True))
    return _monotone(np.exp, _mul(b, log_a), True)


_UNARY: dict[int, Callable[[Bracket], Bracket]] = {
    ca.OP_NEG: lambda a: (-a[1], -a[0]),
    ca.OP_TWICE: lambda a: (2 * a[0], 2 * a[1]),
    ca.OP_INV: _inv,
    ca.OP_SQ: lambda a: _even(a, np.square),
    ca.OP_EXP: lambda a: _monotone(np.exp, a, True),
    ca.OP_LOG: lambda a: _nan_where(a[0] < 0, _monotone(np.log, a, True)),
    ca.OP_SQRT: lambda a: _nan_where(a[0] < 0, _monotone(np.sqrt, a, True)),
    ca.OP_SIN: lambda a: _sin(a, 0.0),
    ca.OP_COS: lambda a: _sin(a, np.pi / 2),
    ca.OP_TAN: _tan,
    ca.OP_ASIN: lambda a: _nan_where(_domain(a, -1, 1), _monotone(np.arcsin, a, True)),
    ca.OP_ACOS: lambda a: _nan_where(_domain(a, -1, 1), _monotone(np.arccos, a, False)),
    ca.OP_ATAN: lambda a: _monotone(np.arctan, a, True),
    ca.OP_SINH: lambda a: _monotone(np.sinh, a, True),
    ca.OP_COSH: lambda a: _even(a, np.cosh),
    ca.OP_TANH: lambda a: _monotone(np.tanh, a, True),
    ca.OP_FABS: lambda a: _even(a, np.abs),
    ca.OP_SIGN: lambda a: (np.sign(a[0]), np.sign(a[1])),  # non-decreasing
}
_BINARY: dict[int, Callable[[Bracket, Bracket], Bracket]] = {
    ca.OP_ADD: lambda a, b: (a[0] + b[0], a[1] + b[1]),
    ca.OP_SUB: lambda a, b: (a[0] - b[1], a[1] - b[0]),
    ca.OP_MUL: _mul,
    ca.OP_DIV: lambda a, b: _mul(a, _inv(b)),
    ca.OP_CONSTPOW: _constpow,
    ca.OP_POW: _pow,
}


_Instruction = tuple[int, tuple[int, ...], tuple[int, ...], float]
_PROGRAMS: dict[int, tuple[ca.Function, list[_Instruction]]] = {}


def _program(fun: ca.Function) -> list[_Instruction]:
    """The instruction list of ``fun`` (cached per function object: reading it through
    CasADi costs more than the interval arithmetic of one instruction)."""
    hit = _PROGRAMS.get(id(fun))
    if hit is not None and hit[0] is fun:
        return hit[1]
    prog: list[_Instruction] = []
    for k in range(fun.n_instructions()):
        op = fun.instruction_id(k)
        const = float(fun.instruction_constant(k)) if op == ca.OP_CONST else 0.0
        if op not in _UNARY and op not in _BINARY and op not in _STRUCTURAL:
            raise UnsupportedOperationError(f"no interval rule for CasADi operation {op}")
        args, res = fun.instruction_input(k), fun.instruction_output(k)
        prog.append((op, tuple(args), tuple(res), const))
    if len(_PROGRAMS) > 64:
        _PROGRAMS.clear()
    _PROGRAMS[id(fun)] = (fun, prog)  # holding fun keeps its id from being reused
    return prog


_STRUCTURAL = (ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST)


def enclose(fun: ca.Function, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Brackets of every output of ``fun`` over the input intervals ``[lo[i], hi[i]]``.

    ``fun`` takes scalar SX inputs and returns scalar outputs. With one input, ``lo`` and
    ``hi`` have shape ``(n,)``: ``n`` intervals; with ``m`` inputs, shape ``(m, n)``: ``n``
    boxes, row ``j`` the intervals of input ``j``. Returns two arrays of shape
    ``(n_out, n)``: lower and upper bounds (``-inf``/``inf`` where unbounded, ``nan``
    where the function is undefined somewhere on the box). The arithmetic rounds to
    nearest (no directed rounding): callers that need a proof widen the brackets.

    Raises
    ------
    UnsupportedOperationError
        If ``fun`` uses an operation without an interval rule here.
    """
    lo = np.atleast_2d(np.asarray(lo, dtype=float))
    hi = np.atleast_2d(np.asarray(hi, dtype=float))
    if lo.shape[0] != fun.n_in() or any(fun.numel_in(j) != 1 for j in range(fun.n_in())):
        raise ValueError(f"enclose: {fun.name()} must take {lo.shape[0]} scalar inputs")
    n = lo.shape[1]
    work: list[Bracket | None] = [None] * fun.sz_w()
    # outputs without an OUTPUT instruction are structurally zero
    out_lo = np.zeros((fun.n_out(), n))
    out_hi = np.zeros((fun.n_out(), n))
    for op, args, res, const in _program(fun):
        if op == ca.OP_INPUT:
            work[res[0]] = (lo[args[0]], hi[args[0]])
        elif op == ca.OP_OUTPUT:
            value = work[args[0]]
            assert value is not None
            out_lo[res[0]], out_hi[res[0]] = value
        elif op == ca.OP_CONST:
            c = np.full(n, const)
            work[res[0]] = (c, c)
        elif op in _UNARY:
            a = work[args[0]]
            assert a is not None
            work[res[0]] = _UNARY[op](a)
        else:
            a, b = work[args[0]], work[args[1]]
            assert a is not None and b is not None
            work[res[0]] = _BINARY[op](a, b)
    return out_lo, out_hi


MIN_WIDTH = 1e-9
"""Width (s) of the brackets below which a non-finite bracket counts as a singularity."""


def first_singularity(
    fun: ca.Function,
    t0: float,
    t1: float,
    *,
    width: float = 0.5,
    chunk: int = 50_000,
    lower: np.ndarray | None = None,
) -> tuple[float, float] | None:
    """The first interval of ``[t0, t1]``, narrower than :data:`MIN_WIDTH` (relative to
    ``t`` beyond 1 s), on which an output of ``fun`` is not finite (or falls below its
    entry of ``lower``, where given); ``None`` if there is none.

    The span is cut into intervals of ``width`` (``chunk`` at a time, so memory stays
    bounded); every interval whose bracket is not finite is bisected until it is finite
    (no singularity there) or narrower than :data:`MIN_WIDTH` (a singularity there).
    """
    bound = None if lower is None else np.asarray(lower, dtype=float).reshape(-1, 1)

    def bad(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        lo, hi = enclose(fun, a, b)
        out = ~(np.isfinite(lo) & np.isfinite(hi)).all(axis=0)
        if bound is not None:
            out |= (lo < bound).any(axis=0)
        return out

    n = max(1, int(np.ceil((t1 - t0) / width)))
    for start in range(0, n, chunk):
        k = np.arange(start, min(n, start + chunk))
        a = t0 + k * width
        b = np.minimum(t0 + (k + 1) * width, t1)
        mask = bad(a, b)
        if not mask.any():
            continue
        # bisect the suspect intervals in time order
        for i in np.nonzero(mask)[0]:
            found = _bisect(bad, float(a[i]), float(b[i]))
            if found is not None:
                return found
    return None


def _bisect(
    bad: Callable[[np.ndarray, np.ndarray], np.ndarray], a: float, b: float
) -> tuple[float, float] | None:
    """The first narrow interval of ``[a, b]`` whose bracket stays bad (the 64 earliest
    suspects are followed at each level)."""
    los, his = np.array([a]), np.array([b])
    while los.size:
        if float(his[0] - los[0]) < MIN_WIDTH * max(1.0, abs(los[0])):
            return float(los[0]), float(his[0])
        mid = 0.5 * (los + his)
        los, his = np.concatenate([los, mid]), np.concatenate([mid, his])
        order = np.argsort(los, kind="stable")
        los, his = los[order], his[order]
        keep = bad(los, his)
        los, his = los[keep][:64], his[keep][:64]
    return None


__all__ = ["MIN_WIDTH", "UnsupportedOperationError", "enclose", "first_singularity"]
