"""Multiple-shooting transcription shared by the dynamic and the kinematic OCP.

Given a discrete map ``X_{i+1} = F(X_i, U_i)`` with ``nx`` states and ``nu`` inputs,
a horizon ``N``, input limits and a stage and terminal cost, :class:`MultipleShootingOCP`
builds the NLP once:

* decision vector ``w = [X_0, U_0, X_1, U_1, ..., U_{N-1}, X_N]`` (stage-interleaved, so
  structure-exploiting solvers can see the stages);
* parameters ``p = [x0, U_prev, vec(ref(0..N)), extra_1, ..., extra_m, c, d, U_c, theta]``
  with ``ref`` of shape ``(N + 1, nx)``, the cost's extra parameters in the order given,
  the centre ``U_c`` of the first-move tube (only with ``first_move_tube``) and, last, the
  model parameters ``theta`` of ``F(X, U, theta)`` (none unless ``model_parameters > 0``;
  an estimated disturbance, for offset-free MPC);
* constraint rows, per stage ``i``: ``X_0 - x0 = 0`` (``i = 0`` only), the rate row
  ``-dU <= U_i - U_{i-1} <= dU`` with ``U_{-1} = U_prev``, the contraction row
  ``c^T U_0 - d <= 0`` (``i = 0`` only, if enabled), the first-move tube
  ``-c_tube <= U_0 - U_c <= c_tube`` (``i = 0`` only, with ``first_move_tube``) and the
  shooting gap ``F(X_i, U_i) - X_{i+1} = 0``;
* the magnitude limits ``|U_i| <= U_max`` as variable bounds;
* cost ``sum_i l(i, X_i, U_i, ref_i, extra) + l_N(X_N, ref_N)``.

Examples
--------
A scalar integrator ``x+ = x + u`` tracking zero:

>>> import casadi as ca
>>> import numpy as np
>>> from auv_lmpc.limits import InputLimits
>>> x, u = ca.SX.sym("x"), ca.SX.sym("u")
>>> ocp = MultipleShootingOCP(
...     ca.Function("F", [x, u], [x + u]), nx=1, nu=1, horizon=2,
...     limits=InputLimits(np.array([1.0]), np.array([0.5])),
...     stage_cost=lambda i, X, U, ref, extra: (X - ref) ** 2 + U**2,
...     terminal_cost=lambda X, ref: (X - ref) ** 2)
>>> ocp.n_w, [idx.tolist() for idx in ocp._u_index], ocp.lbg.size
(5, [[1], [3]], 6)
>>> ocp.stack_parameters(x0=[1.0], u_prev=[0.0], ref=np.zeros((3, 1)), c=[1.0], d=0.0).tolist()
[1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import casadi as ca
import numpy as np

from auv_lmpc.limits import InputLimits

StageCost = Callable[[int, Any, Any, Any, dict[str, Any]], Any]
"""``l(i, X_i, U_i, ref_i, extra)``: the stage cost as a CasADi expression."""
TerminalCost = Callable[[Any, Any], Any]
"""``l_N(X_N, ref_N)``: the terminal cost as a CasADi expression."""
NextStateRow = Callable[[Any, Any], Any]
"""``r(X_1, ref_1)``: a nonlinear contraction row on the first predicted state."""


class MultipleShootingOCP:
    """A tracking OCP transcribed by multiple shooting (see the module docstring).

    Parameters
    ----------
    F
        The discrete map ``X_{i+1} = F(X_i, U_i)`` (a CasADi function).
    nx, nu
        Number of states and inputs.
    horizon
        Number of shooting intervals ``N``.
    limits
        Input magnitude limits (variable bounds) and per-step limits (rate rows).
    stage_cost, terminal_cost
        The cost terms, called on the CasADi symbols of each node.
    contraction
        Include the contraction row ``c^T U_0 <= d``.
    contraction_row
        If given (with ``contraction``), the contraction row is ``r(X_1, ref_1) <= d``
        instead (``c`` is then unused): the sampled-data form of
        :mod:`auv_lmpc.controllers.contraction`.
    extra_parameters
        ``(name, size)`` of model-specific parameters placed between the reference and
        ``c``; the stage cost receives them as ``extra[name]``, and also the initial
        state ``extra["x0"]`` and, with model parameters, ``extra["theta"]``.
    model_parameters
        Size of ``theta``: ``F`` is then called as ``F(X, U, theta)`` with ``theta`` the
        last entries of ``p`` (0: ``F(X, U)``).
    first_move_tube
        ``c_tube > 0``: the row ``|U_0 - U_c|_inf <= c_tube`` around a parameter ``U_c``
        (the candidate tube of ``docs/theory.md`` §7.5); ``None`` (default): no row, no
        parameter (the problem is then exactly the one without the option).
    state_name, input_name, reference_name
        Names of the CasADi symbols (``{state}0``, ``{input}_prev``, ``{input}{i}``,
        ``{reference}``); they label the NLP, not its numbers.
    """

    def __init__(
        self,
        F: ca.Function,
        *,
        nx: int,
        nu: int,
        horizon: int,
        limits: InputLimits,
        stage_cost: StageCost,
        terminal_cost: TerminalCost,
        contraction: bool = True,
        contraction_row: NextStateRow | None = None,
        extra_parameters: Sequence[tuple[str, int]] = (),
        model_parameters: int = 0,
        first_move_tube: float | None = None,
        state_name: str = "x",
        input_name: str = "u",
        reference_name: str = "x_ref",
    ) -> None:
        self.N = N = int(horizon)
        self.nx, self.nu = nx, nu
        self.F = F
        self.limits = limits
        self.contraction = contraction
        self.tube = None if first_move_tube is None else float(first_move_tube)

        # ---- parameters
        p_x0 = ca.SX.sym(f"{state_name}0", nx)
        p_prev = ca.SX.sym(f"{input_name}_prev", nu)
        p_ref = ca.SX.sym(reference_name, nx, N + 1)
        extra = {name: ca.SX.sym(name, size) for name, size in extra_parameters}
        p_c = ca.SX.sym("c", nu)
        p_d = ca.SX.sym("d", 1)
        self.n_theta = int(model_parameters)
        p_theta = ca.SX.sym("theta", self.n_theta)
        self.n_tube = nu if self.tube is not None else 0
        p_centre = ca.SX.sym(f"{input_name}_c", self.n_tube)
        self.p = ca.vertcat(
            p_x0, p_prev, ca.vec(p_ref), *extra.values(), p_c, p_d, p_centre, p_theta
        )
        self._extra_sizes = [size for _, size in extra_parameters]
        theta = [p_theta] if self.n_theta else []
        # What the stage cost may read besides its extra parameters: the initial state and,
        # with model parameters, theta (an offset-free cost's input target uses both).
        context = {"x0": p_x0, **({"theta": p_theta} if self.n_theta else {})}

        # ---- decision vector, constraints, cost
        Xs = [ca.SX.sym(f"X{i}", nx) for i in range(N + 1)]
        Us = [ca.SX.sym(f"{input_name}{i}", nu) for i in range(N)]
        w: list[ca.SX] = []
        g: list[ca.SX] = []
        lbg: list[np.ndarray] = []
        ubg: list[np.ndarray] = []
        J = ca.SX(0)
        self._x_index: list[np.ndarray] = []
        self._u_index: list[np.ndarray] = []
        self.contraction_index: int | None = None
        """Index of the contraction row in ``g`` (``None`` without it)."""
        offset = 0
        for i in range(N):
            w += [Xs[i], Us[i]]
            self._x_index.append(np.arange(offset, offset + nx))
            self._u_index.append(np.arange(offset + nx, offset + nx + nu))
            offset += nx + nu
            if i == 0:
                g.append(Xs[0] - p_x0)
                lbg.append(np.zeros(nx))
                ubg.append(np.zeros(nx))
            prev = p_prev if i == 0 else Us[i - 1]
            g.append(Us[i] - prev)
            lbg.append(-limits.step)
            ubg.append(limits.step)
            if i == 0 and contraction:
                self.contraction_index = sum(int(gi.numel()) for gi in g)
                if contraction_row is None:
                    g.append(ca.dot(p_c, Us[0]) - p_d)
                else:
                    g.append(contraction_row(Xs[1], p_ref[:, 1]) - p_d)
                lbg.append(np.array([-np.inf]))
                ubg.append(np.array([0.0]))
            if i == 0 and self.tube is not None:
                g.append(Us[0] - p_centre)
                lbg.append(np.full(nu, -self.tube))
                ubg.append(np.full(nu, self.tube))
            g.append(F(Xs[i], Us[i], *theta) - Xs[i + 1])
            lbg.append(np.zeros(nx))
            ubg.append(np.zeros(nx))
            J += stage_cost(i, Xs[i], Us[i], p_ref[:, i], {**extra, **context})
        w.append(Xs[N])
        self._x_index.append(np.arange(offset, offset + nx))
        J += terminal_cost(Xs[N], p_ref[:, N])

        self.w = ca.vertcat(*w)
        self.J = J
        self.g = ca.vertcat(*g)
        self.lbg = np.concatenate(lbg)
        self.ubg = np.concatenate(ubg)
        self.n_w = int(self.w.numel())
        self.lbx = np.full(self.n_w, -np.inf)
        self.ubx = np.full(self.n_w, np.inf)
        for idx in self._u_index:
            self.lbx[idx] = limits.lower
            self.ubx[idx] = limits.magnitude

    # ------------------------------------------------------------------ packing
    def nlp(self) -> dict[str, Any]:
        """The NLP as a dict for :func:`casadi.nlpsol`."""
        return {"x": self.w, "p": self.p, "f": self.J, "g": self.g}

    def stack_parameters(
        self,
        x0: Any,
        u_prev: Any,
        ref: Any,
        c: Any,
        d: float,
        extra: Sequence[Any] = (),
        theta: Any = None,
        centre: Any = None,
    ) -> np.ndarray:
        """Stack ``p``; ``ref`` has shape ``(N + 1, nx)``, ``extra`` follows
        ``extra_parameters`` (each flattened), ``theta`` the model parameters, ``centre``
        the first-move tube's centre ``U_c`` (required with ``first_move_tube``)."""
        if len(extra) != len(self._extra_sizes):
            raise ValueError(
                f"expected {len(self._extra_sizes)} extra parameters, got {len(extra)}"
            )
        th = np.zeros(0) if theta is None else np.asarray(theta, float).reshape(-1)
        if th.size != self.n_theta:
            raise ValueError(f"expected {self.n_theta} model parameters, got {th.size}")
        uc = np.zeros(0) if centre is None else np.asarray(centre, float).reshape(-1)
        if uc.size != self.n_tube:
            raise ValueError(f"expected a tube centre of {self.n_tube} entries, got {uc.size}")
        return np.concatenate(
            [
                np.asarray(x0, float),
                np.asarray(u_prev, float),
                np.asarray(ref, float).reshape(-1),
                *(np.asarray(e, float).reshape(-1) for e in extra),
                np.asarray(c, float),
                [float(d)],
                uc,
                th,
            ]
        )

    def pack(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Decision vector from states ``(N + 1, nx)`` and inputs ``(N, nu)``."""
        w = np.empty(self.n_w)
        for i, idx in enumerate(self._x_index):
            w[idx] = X[i]
        for i, idx in enumerate(self._u_index):
            w[idx] = U[i]
        return w

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """States ``(N + 1, nx)`` and inputs ``(N, nu)`` from a decision vector."""
        w = np.asarray(w, dtype=float).reshape(-1)
        X = np.stack([w[idx] for idx in self._x_index])
        U = np.stack([w[idx] for idx in self._u_index])
        return X, U

    def rollout(self, x0: np.ndarray, U: np.ndarray, theta: Any = None) -> np.ndarray:
        """Predicted states ``(len(U) + 1, nx)`` under inputs ``U`` (and model
        parameters ``theta``)."""
        X = np.empty((U.shape[0] + 1, self.nx))
        X[0] = x0
        th = [] if theta is None or not self.n_theta else [theta]
        for i in range(U.shape[0]):
            X[i + 1] = np.asarray(self.F(X[i], U[i], *th)).reshape(-1)
        return X

    def shift_arguments(self, p: Any) -> list[Any]:
        """The arguments of the shift function after ``w_prev`` taken from a parameter
        vector ``p`` (NumPy or CasADi): ``[x0]``, or ``[x0, theta]`` with model parameters."""
        if self.n_theta:
            return [p[: self.nx], p[p.shape[0] - self.n_theta :]]
        return [p[: self.nx]]

    def shift_function(self) -> ca.Function:
        """``w_guess = shift(w_prev, x0[, theta])``: the previous solution moved one sample
        ahead.

        ``X = [x0, X_2, ..., X_N, F(X_N, U_{N-1})]``, ``U = [U_1, ..., U_{N-1}, U_{N-1}]``
        (one CasADi call instead of unpacking in Python); ``theta`` (the model parameters)
        is an argument only if the model has some. Call it as
        ``shift(w_prev, *shift_arguments(p))``.
        """
        w = ca.SX.sym("w_prev", self.n_w)
        x0 = ca.SX.sym("x0", self.nx)
        theta = [ca.SX.sym("theta", self.n_theta)] if self.n_theta else []
        X = [w[idx] for idx in self._x_index]
        U = [w[idx] for idx in self._u_index]
        X_new = [x0, *X[2:], self.F(X[-1], U[-1], *theta)]
        U_new = [*U[1:], U[-1]]
        parts: list[ca.SX] = []
        for i in range(self.N):
            parts += [X_new[i], U_new[i]]
        parts.append(X_new[self.N])
        return ca.Function("shift", [w, x0, *theta], [ca.vertcat(*parts)]).expand()
