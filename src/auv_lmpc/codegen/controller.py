"""``solver = "rti-c"``: the generated C step, built once per configuration and called from
Python through :mod:`ctypes`.

The package is generated (:func:`~auv_lmpc.codegen.generate.write_package`) and compiled
(:func:`~auv_lmpc.codegen.build.build_shared`) into the cache folder
:func:`~auv_lmpc.codegen.build.cache_root` under a key hashed from everything the code
depends on (:func:`describe_problem`: the controller settings, the reference curve and
the vehicle, with the package and CasADi versions), so each configuration compiles once.
Each :class:`CompiledLMPC` owns its ``lmpc_memory``; calls into one library are
serialised by a lock (the generated functions share scratch memory).
"""

from __future__ import annotations

import ctypes
import dataclasses
import hashlib
import os
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from auv_lmpc.allocation import ENUMERATED_THRUSTERS
from auv_lmpc.backstepping import BacksteppingLaw
from auv_lmpc.codegen.build import build_shared, cache_key, cache_root, require_compiler
from auv_lmpc.codegen.generate import CodegenError, CodegenOptions, write_package
from auv_lmpc.controllers.base import ControlStep, StepStatus, checked_disturbance
from auv_lmpc.controllers.integral import PositionIntegral
from auv_lmpc.controllers.lmpc_base import LMPCProblem, resolve_deadline
from auv_lmpc.controllers.ocp import N_DISTURBANCE

_STATUS = (
    StepStatus.OPTIMAL,
    StepStatus.FALLBACK_SOLVER,
    StepStatus.FALLBACK_INFEASIBLE,
    StepStatus.FALLBACK_DEADLINE,
)
_ERRORS = {
    1: "daqp: the QP solve failed",
    2: "daqp: non-finite answer",
    3: "non-finite state or time: no QP solved",
    4: "the generated controller is not initialised",
    5: "line search failed",
    6: "deadline: the solve exceeded its CPU time",
}
_SUPPORTED_FIELDS = {
    "params",
    "reference",
    "law",
    "sampling_period",
    "horizon",
    "weights",
    "limits",
    "contraction",
    "contraction_form",
    "rk4_substeps",
    "name",
    "offset_free",
}
_WRAPPER_FIELDS = {"integral_time", "integral_band"}
"""Settings that ``solver = "rti-c"`` applies in Python around the generated step (the
integral action shifts the measured position before each C step, exactly as the Python
controller does before its own); the standalone C of ``auv-lmpc codegen`` has no code for
them and refuses them."""
_LOCKS: dict[str, threading.Lock] = {}


_KNOWN_CONFIG = {
    "": {
        "kind",
        "sampling_period",
        "horizon",
        "Q",
        "R",
        "P",
        "thrust_max",
        "thrust_rate_max",
        "rk4_substeps",
        "deadline",
        "auxiliary_gains",  # resolved into the law's gains, which the C carries
        "gains",
        "contraction",
        "ipopt",
        "solver",
        "qp",
        "offset_free",
    },
    "qp.": {"solver", "max_sqp_iterations", "sqp_tol", "line_search", "compile"},
}


def check_config(cfg: Any, *, standalone: bool = False) -> None:
    """Refuse ``[controller]`` settings the generated C has no code for (a setting added
    to the Python controller later is refused until the C implements it).

    ``standalone`` is the package of ``auv-lmpc codegen``, which also refuses the settings
    that ``solver = "rti-c"`` applies in Python around the C step (the integral action).

    Raises
    ------
    CodegenError
        Naming the setting, for a non-default value of a setting the C does not know, or a
        QP solver other than DAQP.
    """
    for prefix, model in (("", cfg), ("qp.", cfg.qp)):
        for name, field in type(model).model_fields.items():
            if name in _KNOWN_CONFIG[prefix]:
                continue
            value = getattr(model, name)
            if value == field.get_default(call_default_factory=True):
                continue
            if prefix == "" and name in _WRAPPER_FIELDS:
                if not standalone:
                    continue
                raise CodegenError(
                    f"controller.{name} = {value!r}: the standalone generated C has no"
                    " integral action (solver = 'rti-c' applies it in Python around the C"
                    " step); for auv-lmpc codegen use a scenario without integral_time, or"
                    " add the shift to the measured position before lmpc_step"
                )
            raise CodegenError(
                f"controller.{prefix}{name} = {value!r}: the generated C (solver = 'rti-c',"
                " auv-lmpc codegen) does not implement this setting; leave it at its"
                " default or use solver = 'rti'"
            )
    if cfg.qp.solver not in ("auto", "daqp"):
        raise CodegenError(
            f"controller.qp.solver = {cfg.qp.solver!r}: the generated C solves the condensed "
            "QP with DAQP; use qp.solver = 'auto' or 'daqp'"
        )


def check_supported(problem: LMPCProblem, *, standalone: bool = True) -> None:
    """Refuse a problem the generated C does not implement (never differ silently);
    with ``standalone = False`` (``solver = "rti-c"``) the settings its Python wrapper
    applies around the C step are accepted.

    Raises
    ------
    CodegenError
        For a problem setting the C has no code for (named in the message).
    """
    for f in dataclasses.fields(problem):
        if f.name in _SUPPORTED_FIELDS or (not standalone and f.name in _WRAPPER_FIELDS):
            continue
        value = getattr(problem, f.name)
        default = f.default if f.default is not dataclasses.MISSING else None
        if value != default:
            raise CodegenError(
                f"controller.{f.name} = {value!r}: the generated C does not implement this "
                f"setting; use solver = 'rti' (Python) or the default {default!r}"
            )
    if problem.params.n_thrusters > ENUMERATED_THRUSTERS:
        raise CodegenError(
            f"vehicle.model: {problem.params.n_thrusters} thrusters; the generated C allocates "
            f"the auxiliary thrust exactly for up to {ENUMERATED_THRUSTERS} thrusters"
        )
    if type(problem.law) is not BacksteppingLaw:
        raise CodegenError("the generated C implements the backstepping auxiliary law only")
    if np.any(np.asarray(problem.weights.R, dtype=float) <= 0):
        raise CodegenError(
            "controller.R: the generated C solves the condensed QP with DAQP, which needs a "
            "positive definite Hessian: make every R entry > 0"
        )


def describe_problem(problem: LMPCProblem, options: CodegenOptions) -> dict[str, Any]:
    """Everything the generated code depends on, as JSON-ready data (the cache key)."""
    return {
        "vehicle": problem.params.model_dump(mode="json"),
        "reference": [
            problem.reference.x_expression,
            problem.reference.y_expression,
            # the curve itself (a path reference's label does not identify its waypoints)
            hashlib.sha256(problem.reference._fun.serialize().encode()).hexdigest(),
        ],
        "gains": problem.law.gains.model_dump(mode="json"),
        "sampling_period": problem.sampling_period,
        "horizon": problem.horizon,
        "weights": [
            np.asarray(w, dtype=float).tolist() for w in dataclasses.astuple(problem.weights)
        ],
        "limits": [problem.limits.magnitude.tolist(), problem.limits.step.tolist()],
        "contraction": problem.contraction,
        "contraction_form": problem.contraction_form,
        "rk4_substeps": problem.rk4_substeps,
        "offset_free": problem.offset_free,
        "options": dataclasses.asdict(options),
    }


def compiled_library(problem: LMPCProblem, options: CodegenOptions | None = None) -> Path:
    """The shared library of ``problem``'s generated step, from the cache or built now."""
    opts = options or CodegenOptions()
    check_supported(problem, standalone=False)  # the integral action runs in Python
    cc = require_compiler()
    folder = cache_root() / cache_key(describe_problem(problem, opts))
    lib = folder / "liblmpc.so"
    if lib.exists():
        return lib
    tmp = folder.with_name(f"{folder.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    write_package(problem, tmp, options=opts, scenario_name=problem.name)
    build_shared(tmp, cc)
    try:
        tmp.rename(folder)
    except OSError:  # another process built it first
        import shutil

        shutil.rmtree(tmp, ignore_errors=True)
    if not lib.exists():  # pragma: no cover - rename failed and nobody else built it
        raise CodegenError(f"could not place the compiled controller in {folder}")
    return lib


def _output_type(nu: int) -> type[ctypes.Structure]:
    return type(
        f"lmpc_output_{nu}",
        (ctypes.Structure,),
        {
            "_fields_": [
                ("T", ctypes.c_double * nu),
                ("status", ctypes.c_int),
                ("error", ctypes.c_int),
                ("contraction_margin", ctypes.c_double),
                ("aux_clipped", ctypes.c_int),
                ("qp_iterations", ctypes.c_int),
                ("converged", ctypes.c_int),
                ("V", ctypes.c_double),
                ("T_h", ctypes.c_double * nu),
                ("V_next_aux", ctypes.c_double),
                ("V_next_pred", ctypes.c_double),
                ("compute_time_s", ctypes.c_double),
            ]
        },
    )


class CompiledLMPC:
    """The dynamic LMPC's real-time iteration running as generated C.

    The same controller as :class:`~auv_lmpc.controllers.rti.RealTimeLMPC` with
    ``mode = "rti"`` and ``qp_solver = "daqp"`` (tests hold the two to 1e-8 N).

    Parameters
    ----------
    problem
        The tracking problem.
    options
        SQP settings of the start from the auxiliary roll-out.

    Raises
    ------
    CodegenError
        Without a C compiler, or for a setting the generated C does not implement.

    Examples
    --------
    >>> from auv_lmpc.scenario import load_scenario
    >>> sc = load_scenario("case1")
    >>> ctrl = sc.controller.model_copy(update={"solver": "rti-c"}).build(
    ...     sc.vehicle_params, sc.build_reference())   # doctest: +SKIP
    >>> ctrl.mode, ctrl.qp_solver                       # doctest: +SKIP
    ('rti-c', 'daqp')
    """

    mode = "rti-c"
    qp_solver = "daqp"

    def __init__(self, problem: LMPCProblem, *, options: CodegenOptions | None = None) -> None:
        self.problem = problem
        self.name = problem.name
        self.sampling_period = float(problem.sampling_period)
        self.limits = problem.limits
        opts = options or CodegenOptions()
        self.deadline_s = resolve_deadline(opts.deadline, self.sampling_period)
        self.library_path = compiled_library(problem, opts)
        key = str(self.library_path)
        self._lock = _LOCKS.setdefault(key, threading.Lock())
        lib = ctypes.CDLL(key)
        nu = problem.params.n_thrusters
        out_type = _output_type(nu)
        if lib.lmpc_output_size() != ctypes.sizeof(out_type):
            raise CodegenError("the compiled controller's lmpc_output does not match (rebuild)")
        dbl_p = ctypes.POINTER(ctypes.c_double)
        lib.lmpc_step_mem.argtypes = [ctypes.c_void_p, ctypes.c_double, dbl_p, ctypes.c_void_p]
        lib.lmpc_step_mem.restype = ctypes.c_int
        lib.lmpc_reset_mem.argtypes = [ctypes.c_void_p, ctypes.c_double, dbl_p, dbl_p]
        lib.lmpc_init_mem.argtypes = [ctypes.c_void_p]
        lib.lmpc_set_qp_iteration_limit_mem.argtypes = [ctypes.c_void_p, ctypes.c_int]
        lib.lmpc_set_disturbance_mem.argtypes = [ctypes.c_void_p, dbl_p]
        lib.lmpc_set_disturbance_mem.restype = ctypes.c_int
        self._lib = lib
        self._mem = ctypes.create_string_buffer(lib.lmpc_memory_size())
        self._out = out_type()
        self.offset_free = problem.offset_free
        # the integral action shifts the measured position before each C step, as the
        # Python controller does before its own (LMPCBase.step)
        self.integral = PositionIntegral.of(problem)
        self._x = np.zeros(6)
        self._T0 = np.zeros(nu)
        self._d = np.zeros(N_DISTURBANCE)
        self._d_ptr = self._d.ctypes.data_as(dbl_p)
        self._x_ptr = self._x.ctypes.data_as(dbl_p)
        self._T0_ptr = self._T0.ctypes.data_as(dbl_p)
        self._out_ptr = ctypes.addressof(self._out)
        self._mem_ptr = ctypes.addressof(self._mem)
        self._T_view = np.ctypeslib.as_array(self._out.T)
        with self._lock:
            if lib.lmpc_init_mem(self._mem_ptr) != 0:
                raise CodegenError("lmpc_init failed (DAQP's workspace could not be set up)")

    def run_summary(self) -> dict[str, int | float | bool]:
        """Run-level record: the step ran as generated C (and, with ``integral_time``, the
        integral action's record, as the Python controller's)."""
        integral = {} if self.integral is None else dict(self.integral.summary())
        return {**integral, "qp_data_compiled": True, "generated_c": True}

    def reset(self, t0: float, state0: np.ndarray, command0: np.ndarray) -> None:
        """Forget the warm start; ``command0`` is the thrust applied before ``t0``."""
        self._x[:] = np.asarray(state0, dtype=float)
        self._T0[:] = np.asarray(command0, dtype=float)
        self._d[:] = 0.0  # as lmpc_reset does
        if self.integral is not None:
            self.integral.reset()
        with self._lock:
            self._lib.lmpc_reset_mem(self._mem_ptr, float(t0), self._x_ptr, self._T0_ptr)

    def set_disturbance(self, disturbance: np.ndarray) -> None:
        """The estimated ``[V_x, V_y, b_u, b_v, b_r]`` the generated law and predictor use
        from the next step on (``lmpc_set_disturbance``; ignored unless ``offset_free``).

        Raises
        ------
        DisturbanceError
            If it is not five finite numbers (the previous disturbance is kept).
        """
        self._d[:] = checked_disturbance(disturbance)
        with self._lock:
            self._lib.lmpc_set_disturbance_mem(self._mem_ptr, self._d_ptr)

    @property
    def disturbance(self) -> np.ndarray | None:
        """The disturbance the generated law and predictor use (``None`` unless
        offset-free)."""
        return self._d.copy() if self.offset_free else None

    def set_qp_iteration_limit(self, limit: int) -> None:
        """Bound DAQP's iterations per QP (``0``: DAQP's default; ``-1``: zero iterations,
        every QP fails): a QP that hits the limit falls back to ``T_h``."""
        with self._lock:
            self._lib.lmpc_set_qp_iteration_limit_mem(self._mem_ptr, int(limit))

    def step(self, t: float, state: np.ndarray) -> ControlStep:
        """One sampling instant in C: the thrust to hold over ``[t, t + delta)`` (with
        ``integral_time``, at the state shifted by the integral action)."""
        self._x[:] = state if self.integral is None else self.integral.shifted(t, state)
        out = self._out
        tic = time.perf_counter()
        with self._lock:
            self._lib.lmpc_step_mem(self._mem_ptr, float(t), self._x_ptr, self._out_ptr)
        elapsed = time.perf_counter() - tic
        status = _STATUS[out.status]
        message = _ERRORS.get(out.error) or ("converged" if out.converged else "rti")
        return ControlStep(
            command=self._T_view.copy(),
            status=status,
            solve_time_s=elapsed,
            iterations=out.qp_iterations,
            contraction_margin=out.contraction_margin,
            solver_message=message,
            deadline_s=self.deadline_s,
            compute_time_s=out.compute_time_s,
            extras={
                "V": out.V,
                "V_next_pred": out.V_next_pred,
                "V_next_aux": out.V_next_aux,
                "solver_time_s": elapsed,
                "saturated": float(out.aux_clipped),
            },
        )
