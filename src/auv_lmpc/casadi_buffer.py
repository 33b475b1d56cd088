"""CasADi functions evaluated on preallocated NumPy buffers, without per-call conversion.

Calling a :class:`casadi.Function` from Python converts every NumPy argument to a
``DM`` and every result back (about 15–25 µs per call, whatever the function computes:
``auv-lmpc bench --campaign`` reports what that costs a closed loop). CasADi's
``Function.buffer()`` binds the function's inputs and outputs to fixed memory once;
:class:`BufferedFunction` keeps that memory as NumPy arrays, so that one evaluation is a
copy into the input arrays, the function's own work, and a copy out (under 1 µs of
overhead). It evaluates the same compiled or virtual-machine code as an ordinary call, so
the results are the same bits.

Only dense column vectors (and scalars) are accepted as inputs and outputs, which is what
every function evaluated per step in this package has; one instance evaluates one call at
a time (it is not thread-safe: each controller and plant owns its own). The buffers are
rebuilt after unpickling. With a CasADi without ``Function.buffer`` it makes ordinary
calls (same results).

Examples
--------
>>> import casadi as ca
>>> import numpy as np
>>> x = ca.SX.sym("x", 3)
>>> a = ca.SX.sym("a")
>>> f = BufferedFunction(ca.Function("f", [x, a], [a * x, ca.sumsqr(x)]))
>>> y, s = f(np.array([1.0, 2.0, 3.0]), 2.0)
>>> y.tolist(), s.tolist()
([2.0, 4.0, 6.0], [14.0])
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np


class BufferedFunction:
    """A dense-vector CasADi function called through bound NumPy buffers.

    Parameters
    ----------
    function
        Every input and output a dense column vector or scalar.

    Attributes
    ----------
    function : the wrapped function (for callers that embed it in other graphs)
    inputs : one preallocated array per input; :meth:`evaluate` reads them, so a caller
        may fill them in place instead of passing arguments to :meth:`__call__`

    Raises
    ------
    ValueError
        If an input or output is sparse or not a column vector.
    """

    def __init__(self, function: ca.Function) -> None:
        self.function = function
        shapes = [("input", i, function.sparsity_in(i)) for i in range(function.n_in())]
        shapes += [("output", i, function.sparsity_out(i)) for i in range(function.n_out())]
        for kind, i, sp in shapes:
            if sp.size2() != 1 or not sp.is_dense():
                raise ValueError(
                    f"{function.name()}: {kind} {i} must be a dense column vector, got"
                    f" {sp.size1()}x{sp.size2()} with {sp.nnz()} nonzeros"
                )
        self.inputs = [np.zeros(function.nnz_in(i)) for i in range(function.n_in())]
        self._outputs = [np.zeros(function.nnz_out(i)) for i in range(function.n_out())]
        self._trigger: Any = None
        self._buffer: Any = None

    def _bind(self) -> None:
        if not hasattr(self.function, "buffer"):  # pragma: no cover - CasADi < 3.6
            self._trigger = self._plain_call
            return
        buffer: Any
        buffer, trigger = self.function.buffer()
        for i, arr in enumerate(self.inputs):
            buffer.set_arg(i, arr.data)
        for i, arr in enumerate(self._outputs):
            buffer.set_res(i, arr.data)
        self._buffer, self._trigger = buffer, trigger

    def _plain_call(self) -> None:  # pragma: no cover - CasADi < 3.6
        out: Any = self.function(*self.inputs)
        out = out if isinstance(out, (list, tuple)) else [out]
        for arr, value in zip(self._outputs, out, strict=True):
            arr[:] = np.asarray(value, dtype=float).reshape(-1)

    def evaluate(self) -> list[np.ndarray]:
        """Evaluate on the current :attr:`inputs`; copies of the outputs.

        Raises
        ------
        RuntimeError
            Whatever the function raises (as an ordinary call would).
        """
        if self._trigger is None:
            self._bind()
        self._trigger()
        return [arr.copy() for arr in self._outputs]

    def __call__(self, *args: Any) -> list[np.ndarray]:
        """Copy ``args`` into :attr:`inputs` and :meth:`evaluate`."""
        if len(args) != len(self.inputs):
            raise ValueError(
                f"{self.function.name()} takes {len(self.inputs)} arguments, got {len(args)}"
            )
        for arr, value in zip(self.inputs, args, strict=True):
            arr[:] = value
        return self.evaluate()

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_trigger"] = state["_buffer"] = None
        return state


__all__ = ["BufferedFunction"]
