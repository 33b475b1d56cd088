"""The quadratic subproblem of the tracking OCP, for real-time iterations and SQP.

The cost (9a) is a weighted sum of squares that is *quadratic* in the decision vector, so
its Gauss–Newton Hessian is exact and constant; the only nonlinearity is the RK4
dynamics (9b). Linearising them at a guess ``(X̄, T̄)``,

    X_{i+1} = A_i X_i + B_i T_i + (F(X̄_i, T̄_i) - A_i X̄_i - B_i T̄_i),
    A_i = dF/dX (X̄_i, T̄_i),  B_i = dF/dT (X̄_i, T̄_i),

gives a convex QP in the *absolute* variables (not the step) whose thrust bounds (9d),
rate rows (9e) and contraction row (9f) are the OCP's own: an answer the QP solver
returns satisfies the limits up to its tolerance, wherever the linearisation point.
Three layouts of the same QP (``docs/performance.md`` has the measurements):

:class:`CondensedQP` (``"daqp"``, ``"qpoases"``; the default for short horizons)
    States eliminated, ``X = S T + s``; variables ``T_0..T_{N-1}`` only; dense.
    Active-set solvers hot-start from the previous active set. Condensed by the backward
    recursion (``O(N^2)`` small block products, ``S`` never formed; the answer's states
    by the linearised dynamics).
:class:`StageQP` (``"hpipm"``; the default for long horizons)
    HPIPM's stage-wise layout (Riccati recursion, linear in ``N``). The rate rows
    ``T_i - T_{i-1}`` couple two stages, so stage ``i`` carries a copy ``P_i = T_{i-1}``
    of the previous thrust as an extra state (``P_{i+1} = T_i``); ``X_0 = x0`` is
    eliminated; the first move's rate limit is merged into its bounds. Stage sizes
    ``nx = [0, 10, ..., 10, 6]``, ``nu = [4, ..., 4, 0]``, ``ng = [1, 4, ..., 4, 0]``.
:class:`SparseQP` (``"proxqp"``, ``"osqp"``, ``"qpoases-sparse"``)
    The multiple-shooting QP straight from :meth:`TrackingOCP.nlp` (same ``w``, ``g``,
    ``lbg``/``ubg``, ``lbx``/``ubx``), linearised, for general sparse solvers.

Each is built once into a single CasADi function ``w_new = iterate(w̄, p)`` (QP data,
conic solve and the map back to the OCP's ``w``), so a real-time iteration costs one
call from Python (on bound buffers, :mod:`auv_lmpc.casadi_buffer`).

With the sampled contraction row (built with ``row_residual``) the row is the one
nonlinear constraint the QP linearises, and its curvature belongs in the SQP step's
Lagrangian Hessian: every layout adds ``mu/2 (T_0 - T̄_0)^T J^T J (T_0 - T̄_0)``
(:func:`~auv_lmpc.controllers.contraction.row_curvature`, Gauss–Newton, positive
semidefinite) to its ``T_0`` block and linear term, ``mu`` the row's multiplier from the
previous QP, and returns the answer's multiplier with it: ``(w_new, mu_next) =
iterate(w̄, p, mu)`` (:meth:`QPIteration.solve`). The instantaneous row is linear in
``T_0``: its QP has no such term and keeps the two-argument form.
"""

from __future__ import annotations

import contextlib
import io
import subprocess
import warnings
from typing import Any

import casadi as ca
import numpy as np

from auv_lmpc.casadi_buffer import BufferedFunction
from auv_lmpc.controllers.contraction import row_curvature
from auv_lmpc.controllers.ocp import NX, TrackingOCP

CONDENSED_SOLVERS = ("daqp", "qpoases")
STAGE_SOLVERS = ("hpipm",)
SPARSE_SOLVERS = ("proxqp", "osqp", "qpoases-sparse")
QP_SOLVERS = CONDENSED_SOLVERS + STAGE_SOLVERS + SPARSE_SOLVERS
"""Every accepted ``qp_solver`` name."""
AUTO_CONDENSED_MAX_HORIZON = 20
"""``qp_solver = "auto"`` condenses (DAQP) up to this horizon, uses HPIPM beyond."""

DEFAULT_QP_OPTIONS: dict[str, dict[str, Any]] = {
    "hpipm": {
        "hpipm": {
            "mode": "speed",
            "iter_max": 100,
            "res_g_max": 1e-3,
            "res_b_max": 1e-8,
            "res_d_max": 1e-8,
            "res_m_max": 1e-6,
        }
    },
    "qpoases": {"printLevel": "none", "sparse": False},
    "qpoases-sparse": {"printLevel": "none", "sparse": True},
    "daqp": {},
    "osqp": {
        "osqp": {
            "verbose": False,
            "eps_abs": 1e-8,
            "eps_rel": 1e-8,
            "max_iter": 20000,
            "polish": True,
        }
    },
    "proxqp": {"proxqp": {"eps_abs": 1e-8}},
}
"""Per-solver defaults, merged under the caller's ``qp_options``."""


class QPSolveError(RuntimeError):
    """The QP solver failed or returned a non-finite answer."""


def resolve_qp_solver(name: str, horizon: int) -> str:
    """The concrete solver for ``name`` (``"auto"`` picks by horizon)."""
    if name == "auto":
        return "daqp" if horizon <= AUTO_CONDENSED_MAX_HORIZON else "hpipm"
    if name not in QP_SOLVERS:
        raise ValueError(f"unknown QP solver {name!r}; use auto or one of {', '.join(QP_SOLVERS)}")
    return name


def _conic(name: str, H: ca.Sparsity, A: ca.Sparsity, options: dict[str, Any]) -> ca.Function:
    plugin = name.removesuffix("-sparse")
    opts = {**DEFAULT_QP_OPTIONS.get(name, {}), **options}
    opts["error_on_fail"] = True  # a failed solve raises from the enclosing function
    return ca.conic(f"lmpc_qp_{plugin}", plugin, {"h": H, "a": A}, opts)


def _next_weight(lam: Any, g_norm: Any) -> Any:
    """The sampled row's multiplier in J units, ``max(lam, 0) / |d phi / dT|`` (0 where the
    row is void, ``|d phi / dT| <= 1e-12``): ``lam`` is the normalised row's multiplier
    (``c = grad / |grad|``), the row ``phi(T_0) - V_h <= 0`` has ``lam / |grad|``."""
    return ca.fmax(lam, 0) / ca.fmax(g_norm, 1e-12) * (g_norm > 1e-12)


def _diag(v: np.ndarray) -> ca.DM:
    """``diag(v)`` with only the diagonal stored (no products with its zeros)."""
    return ca.DM(ca.Sparsity.diag(len(v)), np.asarray(v, dtype=float))


class _OCPPieces:
    """Symbolic pieces every layout needs: parameters split, linearised stages.

    ``sym`` is :class:`casadi.SX` (scalar graph, for sparse assembly) or
    :class:`casadi.MX` (matrix graph: dense products stay single BLAS-like nodes).
    """

    def __init__(
        self, ocp: TrackingOCP, sym: Any = ca.SX, row_residual: ca.Function | None = None
    ) -> None:
        N, nu = ocp.N, ocp.nu
        self.p = p = sym.sym("p", ocp.p.shape[0])
        self.x0 = p[:NX]
        self.T_prev = p[NX : NX + nu]
        k = NX + nu + NX * (N + 1)
        self.ref = ca.reshape(p[NX + nu : k], NX, N + 1)
        self.c = p[k : k + nu]
        self.d = p[k + nu]
        self.w_bar = w_bar = sym.sym("w_bar", ocp.n_w)
        x = ca.SX.sym("x", NX)
        T = ca.SX.sym("T", nu)
        # Model parameters (an estimated disturbance) are the last entries of p.
        theta = [ca.SX.sym("theta", ocp.n_theta)] if ocp.n_theta else []
        p_theta = [p[p.shape[0] - ocp.n_theta :]] if ocp.n_theta else []
        Fx = ocp.F(x, T, *theta)
        J = ca.jacobian(Fx, ca.vertcat(x, T))
        lin = ca.Function("lin", [x, T, *theta], [Fx, J[:, :NX], J[:, NX:]]).expand()
        self.A: list[Any] = []
        self.B: list[Any] = []
        self.r: list[Any] = []  # X_{k+1} = A_k X_k + B_k T_k + r_k (r_0 absorbs X_0 = x0)
        self.Ub: list[Any] = []
        self.F_bar: list[Any] = []
        for i in range(N):
            xi, ui = ocp._x_index[i], ocp._u_index[i]
            Xb = self.x0 if i == 0 else w_bar[int(xi[0]) : int(xi[-1]) + 1]
            Ub = w_bar[int(ui[0]) : int(ui[-1]) + 1]
            F_bar, Ak, Bk = lin(Xb, Ub, *p_theta)
            self.A.append(Ak)
            self.B.append(Bk)
            self.Ub.append(Ub)
            self.F_bar.append(F_bar)
            self.r.append(F_bar - ca.mtimes(Bk, Ub) - (0 if i == 0 else ca.mtimes(Ak, Xb)))
        Qd, Rd, Pd = (
            np.asarray(v, dtype=float) for v in (ocp.weights.Q, ocp.weights.R, ocp.weights.P)
        )
        self.Q, self.R, self.P = Qd, Rd, Pd
        self.T_max = ocp.limits.upper
        self.T_min = ocp.limits.lower
        self.dT = ocp.limits.step
        self.first_lb = ca.fmax(self.T_min, self.T_prev - self.dT)
        self.first_ub = ca.fmin(self.T_max, self.T_prev + self.dT)
        if ocp.tube is not None:  # the candidate tube |T_0 - T_c| <= c_T: more box bounds
            centre = p[k + nu + 1 : k + 2 * nu + 1]
            self.first_lb = ca.fmax(self.first_lb, centre - ocp.tube)
            self.first_ub = ca.fmin(self.first_ub, centre + ocp.tube)
        # The sampled row's curvature: mu J^T J in the T_0 block (mu the row's multiplier)
        curv = row_residual is not None and ocp.contraction
        self.mu = sym.sym("mu") if curv else None
        self.H_row: Any = None
        self.q_row: Any = None
        self.g_norm: Any = None
        if row_residual is not None and curv:
            self.H_row, self.q_row, self.g_norm = row_curvature(
                row_residual, self.F_bar[0], self.B[0], self.Ub[0], self.ref[:, 1], self.mu
            )
        # Offset-free: the input cost is ||T_i - T_w||_R^2, a linear term -2 R T_w per stage.
        self.q_input = (
            -2 * ca.DM(Rd) * ocp.input_target(self.x0, p_theta[0])
            if ocp.input_target is not None
            else None
        )


class QPIteration:
    """``iterate(w̄, p)``: one Gauss–Newton SQP step of the OCP, as a CasADi function.

    Subclasses build the QP data and the map back to ``w``; this class wraps the call.
    """

    solver_name: str
    iterate: ca.Function
    n_z: int
    row_curvature: bool = False
    """Whether the QP carries the sampled row's curvature (built with ``row_residual``):
    ``iterate(w̄, p, mu) -> (w, mu_next)``, see :meth:`solve`."""

    def __call__(self, w_bar: np.ndarray, p: np.ndarray, *, shifted: bool = False) -> np.ndarray:
        """The QP answer in the OCP's layout (with the row's curvature weight 0).

        With ``shifted=True``, ``w_bar`` is the *previous* solution and the linearisation
        point is its shift (the ``shift`` function given at construction), inside the
        same call.
        """
        return self.solve(w_bar, p, shifted=shifted)[0]

    def solve(
        self, w_bar: np.ndarray, p: np.ndarray, *, shifted: bool = False, row_weight: float = 0.0
    ) -> tuple[np.ndarray, float]:
        """The QP answer in the OCP's layout and the sampled row's multiplier.

        With :attr:`row_curvature`, the Hessian's ``T_0`` block carries
        ``row_weight * J^T J`` (:func:`~auv_lmpc.controllers.contraction.row_curvature`: the
        Lagrangian term ``lambda d^2 phi / dT_0^2`` of an SQP step on the row
        ``phi(T_0) <= V_h``, Gauss–Newton), and the second result is the multiplier of that
        row in J units (the normalised row's multiplier over ``|d phi / dT|``), the weight
        for the next QP; without it, ``row_weight`` is ignored and the second result is 0.
        See :meth:`__call__` for ``shifted``.

        CasADi prints a failing conic's whole input data to ``sys.stderr`` (hundreds of
        lines); that text is captured here and reduced to the one-line message of the
        raised :class:`QPSolveError` (the fallback is logged at debug level by the LMPC).

        Raises
        ------
        QPSolveError
            If the QP solver fails or the answer is not finite.
        """
        sink = io.StringIO()
        try:
            with contextlib.redirect_stderr(sink):
                w, weight = self._evaluate(w_bar, p, shifted, row_weight)
        except RuntimeError as exc:
            raise QPSolveError(f"{self.solver_name}: {str(exc).splitlines()[0][:200]}") from None
        out = np.asarray(w.full() if isinstance(w, ca.DM) else w, dtype=float).reshape(-1)
        if not np.all(np.isfinite(out)):
            raise QPSolveError(f"{self.solver_name}: non-finite answer")
        return out, weight

    def _evaluate(
        self, w_bar: np.ndarray, p: np.ndarray, shifted: bool, row_weight: float
    ) -> tuple[Any, float]:
        """One QP iteration (may raise whatever CasADi or the conic raises)."""
        extra = [row_weight] if self.row_curvature else []
        if self._split is None:
            fun = self._calls[1] if shifted else self._calls[0]
            if fun is None:
                raise ValueError("shifted=True needs the shift function at construction")
            res = fun(w_bar, p, *extra)
            return res[0], float(res[1][0]) if self.row_curvature else 0.0
        data, conic, build_w = self._split
        if shifted:
            if self._shift_fn is None:
                raise ValueError("shifted=True needs the shift function at construction")
            args = self._ocp.shift_arguments(np.asarray(p))
            w_bar = self._shift_fn(w_bar, *args).full().reshape(-1)
        outs = data(w_bar, p, *extra)
        sol = conic(
            h=outs[0],
            g=outs[1],
            a=outs[2],
            lba=outs[3],
            uba=outs[4],
            lbx=outs[5],
            ubx=outs[6],
        )
        w = build_w(sol["x"], w_bar, p, outs)
        if not self.row_curvature:
            return w, 0.0
        weight = _next_weight(sol["lam_a"][self._row], outs[-1])
        return w, float(ca.DM(weight))

    def _wrap(
        self,
        data: ca.Function,
        build_w: Any,
        conic: ca.Function,
        ocp: TrackingOCP,
        compile_data: bool | str,
        *,
        shift: ca.Function | None,
        fused: bool = True,
        row: int | None = None,
    ) -> None:
        """``data(w̄, p[, mu])`` gives the conic's inputs (``h, g, a, lba, uba, lbx, ubx``),
        the extras ``build_w`` reads and, last with the row's curvature, ``|d phi / dT|``;
        ``row`` is then the index of the sampled row among the conic's rows."""
        self.compiled = False
        self.row_curvature = row is not None
        self._row = -1 if row is None else int(row)
        if compile_data:  # True, or "auto": compile if a C compiler is available
            try:
                data = compiled(data)
                self.compiled = True
            except (OSError, subprocess.SubprocessError) as exc:
                if compile_data is True:
                    warnings.warn(
                        f"QP data not compiled ({exc}); using the CasADi VM", stacklevel=3
                    )
        self.data = data
        self._ocp = ocp
        self._shift_fn = shift
        self._split: tuple[ca.Function, ca.Function, Any] | None = None
        if not fused:  # HPIPM's interface crashes when embedded in an MX function
            self._split = (data, conic, build_w)
            return
        wb = ca.MX.sym("w_bar", ocp.n_w)
        pp = ca.MX.sym("p", ocp.p.shape[0])
        mu = [ca.MX.sym("mu")] if self.row_curvature else []

        def graph(w_lin: ca.MX) -> list[ca.MX]:
            outs = data(w_lin, pp, *mu)
            sol = conic(
                h=outs[0], g=outs[1], a=outs[2], lba=outs[3], uba=outs[4], lbx=outs[5], ubx=outs[6]
            )
            w = build_w(sol["x"], w_lin, pp, outs)
            if not self.row_curvature:
                return [w]
            return [w, _next_weight(sol["lam_a"][self._row], outs[-1])]

        tag = self.solver_name.replace("-", "_")
        self.iterate = ca.Function(f"iterate_{tag}", [wb, pp, *mu], graph(wb))
        self._iterate_shifted: ca.Function | None = None
        if shift is not None:
            self._iterate_shifted = ca.Function(
                f"iterate_shifted_{tag}",
                [wb, pp, *mu],
                graph(shift(wb, *ocp.shift_arguments(pp))),
            )
        # Evaluated on bound buffers: no conversion per call (same code, same bits).
        self._calls = (
            BufferedFunction(self.iterate),
            None if self._iterate_shifted is None else BufferedFunction(self._iterate_shifted),
        )


class CondensedQP(QPIteration):
    """The condensed QP (states eliminated); see the module docstring."""

    def __init__(
        self,
        ocp: TrackingOCP,
        solver: str = "daqp",
        options: dict[str, Any] | None = None,
        *,
        shift: ca.Function | None = None,
        compile_data: bool | str = False,
        row_residual: ca.Function | None = None,
    ) -> None:
        self.solver_name = solver
        N, nu = ocp.N, ocp.nu
        pc = _OCPPieces(ocp, ca.MX, row_residual)
        n_u = N * nu
        # Free response s_k (X_k at T = 0): s_1 = r_0, s_{k+1} = A_k s_k + r_k.
        s_free: list[ca.MX] = [pc.r[0]]
        for k in range(1, N):
            s_free.append(ca.mtimes(pc.A[k], s_free[-1]) + pc.r[k])
        # Backward condensing, O(N^2): with P_N = W_N, P_k = W_k + A_k^T P_{k+1} A_k and
        # g_N = W_N (s_N - ref_N), g_k = W_k (s_k - ref_k) + A_k^T g_{k+1} (W_k = 2 Q,
        # W_N = 2 P), the Hessian's blocks are H_jj = B_j^T P_{j+1} B_j + 2 R and
        # H_ij = B_i^T A_{i+1}^T ... A_j^T P_{j+1} B_j (i < j), the gradient q_j = B_j^T g_{j+1}:
        # the cost sum_k |X_k - ref_k|^2_{W_k} + |T|^2_{2R} of X = S T + s, without forming S.
        A_T = [None] + [pc.A[k].T for k in range(1, N)]
        B_T = [pc.B[j].T for j in range(N)]
        W = [_diag(2 * pc.Q)] * N + [_diag(2 * pc.P)]  # W[k] for k >= 1
        P_k: list[Any] = [None] * (N + 1)
        g_k: list[Any] = [None] * (N + 1)
        P_k[N] = W[N]
        g_k[N] = ca.mtimes(W[N], s_free[N - 1] - pc.ref[:, N])
        for k in range(N - 1, 0, -1):
            P_k[k] = W[k] + ca.mtimes(ca.mtimes(A_T[k], P_k[k + 1]), pc.A[k])
            g_k[k] = ca.mtimes(W[k], s_free[k - 1] - pc.ref[:, k]) + ca.mtimes(A_T[k], g_k[k + 1])
        blocks: list[list[Any]] = [[None] * N for _ in range(N)]
        R2 = _diag(2 * pc.R)
        for j in range(N):
            G = ca.mtimes(P_k[j + 1], pc.B[j])
            blocks[j][j] = ca.mtimes(B_T[j], G) + R2
            for i in range(j - 1, -1, -1):
                G = ca.mtimes(A_T[i + 1], G)
                blocks[i][j] = ca.mtimes(B_T[i], G)
                blocks[j][i] = blocks[i][j].T
        if pc.H_row is not None:  # the sampled row's curvature (contraction.row_curvature)
            blocks[0][0] = blocks[0][0] + pc.H_row
        H = ca.blockcat(blocks)
        q = ca.vertcat(*(ca.mtimes(B_T[j], g_k[j + 1]) for j in range(N)))
        if pc.q_input is not None:
            q = q + ca.repmat(pc.q_input, N, 1)
        if pc.q_row is not None:
            q = q + ca.vertcat(pc.q_row, ca.MX(n_u - nu, 1))
        D = np.zeros(((N - 1) * nu, n_u))  # -dT <= T_k - T_{k-1} <= dT   (9e)
        for k in range(1, N):
            D[(k - 1) * nu : k * nu, k * nu : (k + 1) * nu] = np.eye(nu)
            D[(k - 1) * nu : k * nu, (k - 1) * nu : k * nu] = -np.eye(nu)
        A: ca.MX = ca.MX(ca.DM(D))
        lbA: ca.MX = ca.MX(ca.DM(np.tile(-pc.dT, N - 1)))
        ubA: ca.MX = ca.MX(ca.DM(np.tile(pc.dT, N - 1)))
        if ocp.contraction:  # c^T T_0 <= d   (9f)
            A = ca.vertcat(A, ca.horzcat(pc.c.T, ca.MX(1, n_u - nu)))
            lbA = ca.vertcat(lbA, -np.inf)
            ubA = ca.vertcat(ubA, pc.d)
        lbu = ca.vertcat(pc.first_lb, ca.DM(np.tile(pc.T_min, N - 1)))  # (9d)
        ubu = ca.vertcat(pc.first_ub, ca.DM(np.tile(pc.T_max, N - 1)))
        curv = pc.mu is not None
        inputs: list[Any] = [pc.w_bar, pc.p, *([pc.mu] if curv else [])]
        outputs: list[Any] = [
            ca.densify(H),
            q,
            ca.densify(A),
            lbA,
            ubA,
            lbu,
            ubu,
            ca.horzcat(*pc.A[1:]) if N > 1 else ca.MX(NX, 0),
            ca.horzcat(*pc.B),
            ca.horzcat(*pc.r),
            *([pc.g_norm] if curv else []),
        ]
        data = ca.Function("condensed_qp_data", inputs, outputs)
        conic = _conic(
            solver, ca.Sparsity.dense(n_u, n_u), ca.Sparsity.dense(A.shape[0], n_u), options or {}
        )
        self.n_z = n_u

        def build_w(U: ca.MX, wb: ca.MX, pp: ca.MX, outs: list[ca.MX]) -> ca.MX:
            # the states by the linearised dynamics, X_{k+1} = A_k X_k + B_k T_k + r_k
            Um = ca.reshape(U, nu, N)
            parts: list[ca.MX] = [pp[:NX]]
            X = ca.MX(NX, 1)
            for k in range(N):
                step = ca.mtimes(outs[8][:, k * nu : (k + 1) * nu], Um[:, k]) + outs[9][:, k]
                X = step if k == 0 else ca.mtimes(outs[7][:, (k - 1) * NX : k * NX], X) + step
                parts += [Um[:, k], X]
            return ca.vertcat(*parts)

        row = A.shape[0] - 1 if curv else None  # the sampled row is the last one
        self._wrap(data, build_w, conic, ocp, compile_data, shift=shift, row=row)


class StageQP(QPIteration):
    """The stage-wise QP for HPIPM; see the module docstring."""

    def __init__(
        self,
        ocp: TrackingOCP,
        solver: str = "hpipm",
        options: dict[str, Any] | None = None,
        *,
        shift: ca.Function | None = None,
        compile_data: bool | str = False,
        row_residual: ca.Function | None = None,
    ) -> None:
        self.solver_name = solver
        N, nu = ocp.N, ocp.nu
        pc = _OCPPieces(ocp, ca.SX, row_residual)
        # z = [T_0 | X_1 P_1 T_1 | ... | X_{N-1} P_{N-1} T_{N-1} | X_N]
        nxs = [0] + [NX + nu] * (N - 1) + [NX]
        nus = [nu] * N + [0]
        ngs = [1 if ocp.contraction else 0] + [nu] * (N - 1) + [0]
        offsets = np.cumsum([0] + [a + b for a, b in zip(nxs, nus, strict=True)])
        n_z = int(offsets[-1])
        x_of = [int(offsets[k]) for k in range(N + 1)]
        u_of = [int(offsets[k]) + nxs[k] for k in range(N + 1)]
        h_diag = np.zeros(n_z)
        q = ca.SX.zeros(n_z)
        for k in range(N + 1):
            if k >= 1:
                W = pc.P if k == N else pc.Q
                h_diag[x_of[k] : x_of[k] + NX] = 2 * W
                q[x_of[k] : x_of[k] + NX] = -2 * W * pc.ref[:, k]
            if k < N:
                h_diag[u_of[k] : u_of[k] + nu] = 2 * pc.R
                if pc.q_input is not None:
                    q[u_of[k] : u_of[k] + nu] = pc.q_input
        H = ca.SX(ca.DM(ca.Sparsity.diag(n_z), h_diag))
        if pc.H_row is not None:  # the sampled row's curvature (contraction.row_curvature)
            u0 = slice(u_of[0], u_of[0] + nu)
            H[u0, u0] = H[u0, u0] + pc.H_row
            q[u0] = q[u0] + pc.q_row
        n_a = sum(nxs[1:]) + sum(ngs)
        A = ca.SX(n_a, n_z)
        lba = ca.SX.zeros(n_a)
        uba = ca.SX.zeros(n_a)
        lbz = ca.SX(ca.DM.inf(n_z) * -1)
        ubz = ca.SX(ca.DM.inf(n_z))
        row = 0
        eye_x, eye_u = ca.DM.eye(NX), ca.DM.eye(nu)
        for k in range(N):  # HPIPM's row order: dynamics of stage k, then its rows
            nxt = x_of[k + 1]
            A[row : row + NX, u_of[k] : u_of[k] + nu] = pc.B[k]
            if k >= 1:
                A[row : row + NX, x_of[k] : x_of[k] + NX] = pc.A[k]
            A[row : row + NX, nxt : nxt + NX] = -eye_x
            lba[row : row + NX] = -pc.r[k]
            uba[row : row + NX] = -pc.r[k]
            row += NX
            if k + 1 < N:  # P_{k+1} = T_k
                A[row : row + nu, u_of[k] : u_of[k] + nu] = eye_u
                A[row : row + nu, nxt + NX : nxt + NX + nu] = -eye_u
                row += nu
            if k == 0 and ocp.contraction:  # c^T T_0 <= d   (9f)
                contraction_row = row
                A[row, u_of[0] : u_of[0] + nu] = pc.c.T
                lba[row] = -np.inf
                uba[row] = pc.d
                row += 1
            if k >= 1:  # -dT <= T_k - P_k <= dT   (9e)
                A[row : row + nu, u_of[k] : u_of[k] + nu] = eye_u
                A[row : row + nu, x_of[k] + NX : x_of[k] + NX + nu] = -eye_u
                lba[row : row + nu] = -pc.dT
                uba[row : row + nu] = pc.dT
                row += nu
            lbz[u_of[k] : u_of[k] + nu] = pc.first_lb if k == 0 else pc.T_min  # (9d)
            ubz[u_of[k] : u_of[k] + nu] = pc.first_ub if k == 0 else pc.T_max
        curv = pc.mu is not None
        inputs: list[Any] = [pc.w_bar, pc.p, *([pc.mu] if curv else [])]
        outputs: list[Any] = [H, q, A, lba, uba, lbz, ubz, *([pc.g_norm] if curv else [])]
        data = ca.Function("stage_qp_data", inputs, outputs).expand()
        to_w = np.empty(ocp.n_w, dtype=int)  # w = [z; x0][to_w]
        for k in range(N + 1):
            if k >= 1:
                to_w[ocp._x_index[k]] = np.arange(x_of[k], x_of[k] + NX)
            if k < N:
                to_w[ocp._u_index[k]] = np.arange(u_of[k], u_of[k] + nu)
        to_w[ocp._x_index[0]] = n_z + np.arange(NX)
        self.structure = {"N": N, "nx": nxs, "nu": nus, "ng": ngs}
        opts = dict(options or {})
        for key, value in self.structure.items():
            opts.setdefault(key, value)
        conic = _conic(solver, H.sparsity(), A.sparsity(), opts)
        self.n_z = n_z
        index = [int(i) for i in to_w]

        def build_w(z: ca.DM, wb: np.ndarray, pp: np.ndarray, outs: Any) -> np.ndarray:
            return np.concatenate([z.full().reshape(-1), np.asarray(pp)[:NX]])[index]

        sampled_row = contraction_row if curv else None
        self._wrap(
            data, build_w, conic, ocp, compile_data, shift=shift, fused=False, row=sampled_row
        )


class SparseQP(QPIteration):
    """The multiple-shooting QP of :meth:`TrackingOCP.nlp`, linearised, for sparse conics."""

    def __init__(
        self,
        ocp: TrackingOCP,
        solver: str = "osqp",
        options: dict[str, Any] | None = None,
        *,
        shift: ca.Function | None = None,
        compile_data: bool | str = False,
        row_residual: ca.Function | None = None,
    ) -> None:
        self.solver_name = solver
        nlp = ocp.nlp()
        w, p, J, g = nlp["x"], nlp["p"], nlp["f"], nlp["g"]
        H, q = ca.hessian(J, w)
        q0 = ca.substitute(q, w, ca.DM.zeros(w.shape))
        w_bar = ca.SX.sym("w_bar", w.shape)
        A_bar = ca.substitute(ca.jacobian(g, w), w, w_bar)
        g0 = ca.substitute(g, w, w_bar) - A_bar @ w_bar
        Hn = ca.SX(ca.evalf(H))
        curv = row_residual is not None and ocp.contraction_index is not None
        mu: list[Any] = [ca.SX.sym("mu")] if curv else []
        g_norm: list[Any] = []
        if (
            curv and row_residual is not None
        ):  # the sampled row's curvature (contraction.row_curvature) in the T_0 block
            nu = ocp.nu
            u0 = [int(i) for i in ocp._u_index[0]]
            T0 = w_bar[u0]
            theta = [p[p.shape[0] - ocp.n_theta :]] if ocp.n_theta else []
            x1 = ocp.F(p[:NX], T0, *theta)
            ref1 = p[NX + nu + NX : NX + nu + 2 * NX]
            H_row, q_row, norm = row_curvature(
                row_residual, x1, ca.jacobian(x1, T0), T0, ref1, mu[0]
            )
            Hn[u0, u0] = Hn[u0, u0] + H_row
            q0 = ca.SX(q0)
            q0[u0] = q0[u0] + q_row
            g_norm = [norm]
        data = ca.Function(
            "sparse_qp_data",
            [w_bar, p, *mu],
            [
                Hn,
                q0,
                A_bar,
                ocp.lbg - g0,
                ocp.ubg - g0,
                ca.DM(ocp.lbx),
                ca.DM(ocp.ubx),
                *g_norm,
            ],
        ).expand()
        conic = _conic(solver, Hn.sparsity(), A_bar.sparsity(), options or {})
        self.n_z = ocp.n_w

        def build_w(z: ca.MX, wb: ca.MX, pp: ca.MX, outs: list[ca.MX]) -> ca.MX:
            return z

        sampled_row = ocp.contraction_index if curv else None
        self._wrap(data, build_w, conic, ocp, compile_data, shift=shift, row=sampled_row)


def make_qp(
    ocp: TrackingOCP,
    solver: str,
    options: dict[str, Any] | None = None,
    *,
    shift: ca.Function | None = None,
    compile_data: bool | str = False,
    row_residual: ca.Function | None = None,
) -> QPIteration:
    """The QP iteration for ``solver`` (a name from :data:`QP_SOLVERS` or ``"auto"``);
    with ``row_residual`` (:attr:`SampledContraction.residual
    <auv_lmpc.controllers.contraction.SampledContraction.residual>`) its Hessian carries
    the sampled row's curvature (:meth:`QPIteration.solve`)."""
    name = resolve_qp_solver(solver, ocp.N)
    cls: type[CondensedQP | StageQP | SparseQP]
    if name in CONDENSED_SOLVERS:
        cls = CondensedQP
    elif name in STAGE_SOLVERS:
        cls = StageQP
    else:
        cls = SparseQP
    return cls(
        ocp, name, options, shift=shift, compile_data=compile_data, row_residual=row_residual
    )


def compiled(fun: ca.Function) -> ca.Function:
    """``fun`` generated as C, compiled with the system C compiler and loaded.

    The shared library is cached under the user cache directory (keyed by a hash of the
    generated code), so only the first use compiles; a new compile prunes the cache by age
    and size (:mod:`auv_lmpc.cache`). Raises :class:`OSError` if no compiler is available.
    """
    import hashlib
    import os
    import shutil

    from auv_lmpc.cache import cache_dir, evict, touch

    cc = shutil.which(os.environ.get("CC", "gcc")) or shutil.which("cc")
    if cc is None:
        raise OSError("no C compiler found (set CC) for compile_data=True")
    cache = cache_dir()
    cache.mkdir(parents=True, exist_ok=True)
    gen = ca.CodeGenerator(fun.name(), {"with_header": False})
    gen.add(fun)
    code = gen.dump()
    key = hashlib.sha256(code.encode()).hexdigest()[:16]
    lib = cache / f"{fun.name()}_{key}.so"
    if not lib.exists():
        src = cache / f"{fun.name()}_{key}.c"
        src.write_text(code)
        tmp = lib.with_suffix(f".{os.getpid()}.tmp")
        subprocess.run(
            [cc, "-O2", "-fPIC", "-shared", str(src), "-o", str(tmp)],
            check=True,
            capture_output=True,
        )
        tmp.replace(lib)
        src.unlink(missing_ok=True)  # regenerated from the function if ever needed
        evict(cache, keep=lib)
    else:
        touch(lib)
    return ca.external(fun.name(), str(lib))
