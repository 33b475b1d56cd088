"""Write the C99 package of a scenario's dynamic LMPC in real-time-iteration form.

One source of truth: the C is generated from the very CasADi functions the Python
real-time-iteration controller (:class:`~auv_lmpc.controllers.rti.RealTimeLMPC`) runs:

``lmpc_cg_reference``        :class:`~auv_lmpc.reference.Reference`'s curve and its derivatives
``lmpc_cg_law``              the backstepping law and its Lyapunov data (offset-free: with the
                             estimated disturbance, ``BacksteppingLaw._packed_disturbed``)
``lmpc_cg_F``                the RK4 predictor (the auxiliary roll-out)
``lmpc_cg_iterate``          QP data, DAQP solve and map back to ``w`` (one SQP step; with
                             the sampled row also its curvature weight in and the answer's
                             row multiplier out)
``lmpc_cg_iterate_shifted``  the same at the shifted previous solution (one RTI step)

The steps between them (reference window, ``T_h``, contraction row, answer check,
projection, fallback) are the few lines of :mod:`auv_lmpc.controllers.lmpc_base` written
in C in ``templates/lmpc.c``; the tests in ``tests/codegen_test.py`` hold both to the
same thrusts within 1e-8 N. CasADi's DAQP call allocates and frees DAQP's workspace at
each QP; the generated file is patched (two marked places) so that the workspace is set
up once in ``lmpc_init`` and refilled in place (``templates/lmpc_daqp.c``).

DAQP itself is compiled in from its C sources (``codegen/daqp/``: DAQP 0.5.0, the
version whose headers the casadi wheel ships, with its MIT licence), so the package
builds for any target with a C99 compiler.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

import auv_lmpc
from auv_lmpc.allocation import ATTAIN_TOL, BOX_TOL, KKT_TOL, ThrustAllocator
from auv_lmpc.controllers.contraction import SAMPLED_TOL_ABS, SAMPLED_TOL_REL
from auv_lmpc.controllers.lmpc_base import (
    CONTRACTION_TOL,
    LIMIT_TOL,
    LMPCProblem,
    resolve_deadline,
)
from auv_lmpc.controllers.merit import ARMIJO, MAX_HALVINGS, ROUNDOFF
from auv_lmpc.controllers.ocp import N_DISTURBANCE
from auv_lmpc.controllers.qp import CondensedQP
from auv_lmpc.controllers.rti import RealTimeLMPC
from auv_lmpc.integrators import rk4_step
from auv_lmpc.scenario import ScenarioError
from auv_lmpc.vehicle import state_derivative


class CodegenError(ScenarioError):
    """The scenario cannot be generated as C, or the C cannot be built (the message says
    what to change)."""


TEMPLATE_FILES = (
    "lmpc.h",
    "lmpc.c",
    "lmpc_daqp.h",
    "lmpc_daqp.c",
    "example_main.c",
    "Makefile",
    "CMakeLists.txt",
    "README.md",
)
"""The hand-written files of the package (``templates/``), rendered with the scenario's
sizes and constants."""

DAQP_VERSION = "0.5.0"
DAQP_SOURCES = (
    "api.c",
    "auxiliary.c",
    "bnb.c",
    "daqp.c",
    "daqp_prox.c",
    "factorization.c",
    "utils.c",
)
"""DAQP's C sources (``daqp/src/`` of the package), vendored from DAQP 0.5.0."""
DAQP_WARNING_FLAGS = "-Wno-unused-parameter"
"""Warnings silenced for DAQP's own sources only (built without ``PROFILING``, one
timing argument is unused)."""

CASADI_FILE = "lmpc_casadi.c"
CASADI_WARNING_FLAGS = "-Wno-unused-parameter -Wno-unused-variable -Wno-unused-function"
"""Warnings silenced for CasADi's generated file only (``lmpc_casadi.c``): it declares
helpers and arguments it does not use. Every hand-written file builds with ``-Wall
-Wextra -Werror``."""

_PATCHES = (
    (
        "#include <daqp/api.h>\n",
        '#include <daqp/api.h>\n#include "lmpc_daqp.h" /* auv-lmpc: no malloc per QP */\n',
    ),
    (
        "flag = setup_daqp(&d->daqp,&d->work,&(d->res.setup_time));",
        "flag = lmpc_daqp_setup(&d->daqp,&d->work,&(d->res.setup_time)); /* auv-lmpc */",
    ),
    (
        "  free_daqp_workspace(&d->work);\n  free_daqp_ldp(&d->work);\n",
        "  /* auv-lmpc: DAQP's workspace is kept for the next QP (lmpc_daqp.c) */\n",
    ),
    (
        "daqp_default_settings(&p.settings);",
        "daqp_default_settings(&p.settings); lmpc_daqp_settings(&p.settings); /* auv-lmpc */",
    ),
)


@dataclass(frozen=True)
class CodegenOptions:
    """The solver settings the generated step uses (those of ``[controller.qp]``).

    Attributes
    ----------
    max_sqp_iterations : QP solves at most when starting from the auxiliary roll-out
    sqp_tol : convergence tolerance on the scaled step of that start
    deadline : CPU-time budget of the solve (s), ``None``: the sampling period
    line_search : globalise the start's SQP steps by the l1-merit line search
    """

    max_sqp_iterations: int = 200
    sqp_tol: float = 1e-6
    deadline: float | None = None
    line_search: bool = True


@dataclass(frozen=True)
class GeneratedPackage:
    """A written C package.

    Attributes
    ----------
    directory : where it was written
    files : the files, relative to ``directory``
    sizes : the C sizes (``N``, ``NU``, ``NW``, ``NP``, ``NZ``, work sizes)
    """

    directory: Path
    files: tuple[str, ...]
    sizes: dict[str, int]


def daqp_sources() -> Any:
    """The vendored DAQP tree (``include/daqp/*.h``, ``src/*.c``, ``LICENSE``), a
    :mod:`importlib.resources` folder."""
    return resources.files("auv_lmpc.codegen") / "daqp"


def _c(value: float) -> str:
    """A double as a C literal that reads back to the same bits."""
    v = float(value)
    if np.isinf(v):
        return "INFINITY" if v > 0 else "-INFINITY"
    if np.isnan(v):
        raise CodegenError("a constant of the controller is not a number")
    text = repr(v)
    return text if ("e" in text or "." in text) else text + ".0"


def _c_list(values: Any) -> str:
    return ", ".join(_c(v) for v in np.asarray(values, dtype=float).reshape(-1))


def _c_rows(matrix: np.ndarray) -> str:
    return ", ".join("{" + _c_list(row) + "}" for row in np.asarray(matrix, dtype=float))


def render(text: str, values: dict[str, str]) -> str:
    """Replace every ``@KEY@`` of ``text``; every placeholder must be known.

    Examples
    --------
    >>> render("int n = @N@;", {"N": "7"})
    'int n = 7;'
    """
    for key, value in values.items():
        text = text.replace(f"@{key}@", value)
    import re

    left = re.findall(r"@[A-Z_0-9]+@", text)
    if left:
        raise RuntimeError(f"template placeholders without a value: {sorted(set(left))}")
    return text


PLANT_SUBSTEPS = 10
"""RK4 steps per sampling period of ``example_main``'s simulated vehicle."""


def plant_function(problem: LMPCProblem) -> ca.Function:
    """``x_next = plant(x, T)``: ``example_main``'s simulated vehicle, the nominal model
    (:func:`~auv_lmpc.vehicle.state_derivative`) integrated by RK4 over one sampling period
    in :data:`PLANT_SUBSTEPS` steps."""
    params = problem.params
    x = ca.SX.sym("x", 6)
    T = ca.SX.sym("T", params.n_thrusters)
    B = ca.DM(params.B)

    def f(xx: Any, TT: Any) -> Any:
        return state_derivative(params, xx, B @ TT)

    x_next = rk4_step(f, x, T, problem.sampling_period, PLANT_SUBSTEPS)
    return ca.Function("lmpc_cg_plant", [x, T], [ca.densify(x_next)])


def step_functions(controller: RealTimeLMPC) -> list[ca.Function]:
    """The CasADi functions of one Python RTI step, renamed for the C package.

    ``controller`` must run the condensed DAQP QP (:class:`CondensedQP`); its QP data
    must not be a compiled external (built with ``compile_qp_data=False``).
    """
    qp = controller.qp
    if not isinstance(qp, CondensedQP) or qp.solver_name != "daqp":
        raise CodegenError(
            f"controller.qp.solver: the generated C solves the condensed QP with DAQP; "
            f"got {qp.solver_name!r}: use 'auto' or 'daqp'"
        )
    shifted = qp._iterate_shifted
    if shifted is None or qp.compiled:  # pragma: no cover - built below without either
        raise RuntimeError("the QP iteration must be built with the shift and uncompiled")
    ref_fun = controller.reference._fun
    t = ca.MX.sym("t")  # MX: a path reference's curve is a CasADi B-spline (MX only)
    z = ca.SX.sym("z", 15)
    x = ca.SX.sym("x", 6)
    T = ca.SX.sym("T", controller.params.n_thrusters)
    x_ref1 = ca.SX.sym("x_ref1", 6)
    # offset-free: the estimated disturbance theta is the last input of the law, the
    # predictor and the sampled value (and the last entries of the QP parameters p)
    theta = [ca.SX.sym("theta", N_DISTURBANCE)] if controller.offset_free else []
    law = controller.law._packed_disturbed(z, *theta) if theta else controller.law._packed(z)
    V_next, grad = controller.next_lyapunov.function(x, T, x_ref1, *theta)
    wb = ca.MX.sym("w_bar", controller.ocp.n_w)
    pp = ca.MX.sym("p", controller.ocp.p.shape[0])
    # with the sampled row: the row's curvature weight in, the answer's multiplier out
    mu = [ca.MX.sym("mu")] if qp.row_curvature else []
    its = [ca.densify(o) for o in qp.iterate.call([wb, pp, *mu])]
    its_shifted = [ca.densify(o) for o in shifted.call([wb, pp, *mu])]
    return [
        ca.Function("lmpc_cg_reference", [t], [ca.densify(ref_fun(t))]),
        ca.Function("lmpc_cg_law", [z, *theta], [ca.densify(law)]),
        ca.Function("lmpc_cg_F", [x, T, *theta], [ca.densify(controller.ocp.F(x, T, *theta))]),
        ca.Function("lmpc_cg_iterate", [wb, pp, *mu], its),
        ca.Function("lmpc_cg_iterate_shifted", [wb, pp, *mu], its_shifted),
        ca.Function(
            "lmpc_cg_sampled", [x, T, x_ref1, *theta], [ca.densify(V_next), ca.densify(grad)]
        ),
        _dense("lmpc_cg_merit", controller.line_search._terms),
        _dense("lmpc_cg_merit_grad", controller.line_search._with_gradient),
    ]


def _dense(name: str, fun: ca.Function) -> ca.Function:
    """``fun`` renamed, its outputs dense."""
    args = [ca.MX.sym(f"a{i}", fun.sparsity_in(i)) for i in range(fun.n_in())]
    return ca.Function(name, args, [ca.densify(o) for o in fun(*args)])


def build_rti(problem: LMPCProblem) -> RealTimeLMPC:
    """The Python RTI controller whose functions the C is generated from."""
    return RealTimeLMPC(problem, mode="rti", qp_solver="daqp", compile_qp_data=False)


def patch_casadi_source(code: str) -> str:
    """Apply the no-allocation patches to CasADi's generated DAQP call.

    Raises
    ------
    CodegenError
        If the generated code no longer has the expected form (another CasADi version).
    """
    for old, new in _PATCHES:
        if code.count(old) < 1:
            raise CodegenError(
                f"CasADi {ca.CasadiMeta.version()} generated a DAQP call of an unexpected form "
                f"(missing {old.strip()[:60]!r}); the C package supports the casadi version "
                "it was written for (3.6-3.8)"
            )
        code = code.replace(old, new)
    return code


def write_package(
    problem: LMPCProblem,
    out_dir: Path,
    *,
    options: CodegenOptions | None = None,
    scenario_name: str = "scenario",
    scenario_arg: str | None = None,
    example_steps: int = 200,
    initial_state: np.ndarray | None = None,
) -> GeneratedPackage:
    """Generate the C package of ``problem`` into ``out_dir`` (created if needed).

    Parameters
    ----------
    problem
        The tracking problem (as ``LMPCConfig.problem`` builds it).
    out_dir
        Target folder; existing files of the package are overwritten.
    options
        SQP settings of the start from the auxiliary roll-out.
    scenario_name, scenario_arg
        Labels written into the files (the name, and the argument to regenerate).
    example_steps
        Closed-loop steps ``example_main`` runs by default.
    initial_state
        Initial state of ``example_main``'s run (default: the reference's first sample).
    """
    opts = options or CodegenOptions()
    ctrl = build_rti(problem)
    funs = step_functions(ctrl)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    gen = ca.CodeGenerator(CASADI_FILE, {"with_header": True, "casadi_int": "long long int"})
    for f in (*funs, plant_function(problem)):
        if not all(f.sparsity_out(i).is_dense() for i in range(f.n_out())):  # pragma: no cover
            raise RuntimeError(f"{f.name()}: the C step needs dense outputs")
        gen.add(f)
    cwd = Path.cwd()
    import os

    os.chdir(out_dir)
    try:
        gen.generate()
    finally:
        os.chdir(cwd)
    src = out_dir / CASADI_FILE
    src.write_text(patch_casadi_source(src.read_text()))

    params = problem.params
    N, nu = problem.horizon, params.n_thrusters
    sampled = problem.contraction and problem.contraction_form == "sampled"
    sizes = {
        "N": N,
        "NU": nu,
        "NW": ctrl.ocp.n_w,
        "NP": int(ctrl.ocp.p.shape[0]),
        "NZ": ctrl.qp.n_z,
        "NA": (N - 1) * nu + (1 if problem.contraction else 0),
        "NTHETA": ctrl.ocp.n_theta,
        # lmpc.c sets up to 4 arguments and 3 results of a call itself
        "SZ_ARG": max(4, *(int(f.sz_arg()) for f in funs)),
        "SZ_RES": max(3, *(int(f.sz_res()) for f in funs)),
        "SZ_IW": max(1, max(int(f.sz_iw()) for f in funs)),
        "SZ_W": max(int(f.sz_w()) for f in funs),
    }
    x0 = (
        np.asarray(initial_state, dtype=float)
        if initial_state is not None
        else problem.reference.evaluate([0.0]).state[0]
    )
    values = {
        "SCENARIO": scenario_name,
        "SCENARIO_ARG": scenario_arg or scenario_name,
        "VERSION": auv_lmpc.__version__,
        "CASADI": ca.CasadiMeta.version(),
        "DELTA": _c(problem.sampling_period),
        "T_MAX": _c_list(problem.limits.magnitude),
        "T_LOW": _c_list(problem.limits.lower),
        "T_SCALE": _c_list(problem.limits.bound),
        "DEADLINE": _c(resolve_deadline(opts.deadline, problem.sampling_period)),
        "LINE_SEARCH": "1" if opts.line_search else "0",
        "ARMIJO": _c(ARMIJO),
        "MAX_HALVINGS": str(int(MAX_HALVINGS)),
        "ROUNDOFF": _c(ROUNDOFF),
        "DT_MAX": _c_list(problem.limits.step),
        "B_T": _c_rows(params.B.T),
        "B_ROWS": _c_rows(params.B),
        **allocator_constants(ctrl.allocator),
        "CONTRACTION": "1" if problem.contraction else "0",
        "OFFSET_FREE": "1" if problem.offset_free else "0",
        "OFFSET_FREE_WORD": (
            "offset-free (estimated disturbance: lmpc_set_disturbance)"
            if problem.offset_free
            else "nominal"
        ),
        "SAMPLED": "1" if sampled else "0",
        "ROW_CURVATURE": "1" if ctrl.qp.row_curvature else "0",
        "ROW_ITERATIONS": str(int(ctrl.row_iterations)),
        "SAMPLED_TOL_ABS": _c(SAMPLED_TOL_ABS),
        "SAMPLED_TOL_REL": _c(SAMPLED_TOL_REL),
        "CONTRACTION_WORD": (
            ("sampled (V at the next sample)" if sampled else "instantaneous (seed eq. 9f)")
            if problem.contraction
            else "off (plain NMPC)"
        ),
        "LIMIT_TOL": _c(LIMIT_TOL),
        "CONTRACTION_TOL": _c(CONTRACTION_TOL),
        "MAX_SQP": str(int(opts.max_sqp_iterations)),
        "SQP_TOL": _c(opts.sqp_tol),
        "STEPS": str(int(example_steps)),
        "X0": _c_list(x0),
        "PLANT_SUBSTEPS": str(PLANT_SUBSTEPS),
        "CASADI_WARNING_FLAGS": CASADI_WARNING_FLAGS,
        "CASADI_WARNING_FLAGS_CMAKE": CASADI_WARNING_FLAGS.replace(" ", ";"),
        "DAQP_WARNING_FLAGS": DAQP_WARNING_FLAGS,
        "DAQP_VERSION": DAQP_VERSION,
        "DAQP_SOURCES": " ".join(f"daqp/src/{name}" for name in DAQP_SOURCES),
        "DAQP_OBJECTS": " ".join(f"daqp/src/{Path(name).stem}.o" for name in DAQP_SOURCES),
        "NA": str(sizes["NA"]),
        "MEMORY_BYTES": str(memory_bytes(sizes)),
        "MEMORY_BYTES_32": str(memory_bytes(sizes, pointer_bytes=4)),
        "DAQP_BYTES": str(daqp_bytes(sizes["NZ"], sizes["NA"])),
        **{k: str(v) for k, v in sizes.items()},
    }
    templates = resources.files("auv_lmpc.codegen") / "templates"
    for name in TEMPLATE_FILES:
        (out_dir / name).write_text(render((templates / name).read_text(), values))
    vendored = daqp_sources()
    daqp_files = [
        *(
            f"include/daqp/{h.name}"
            for h in vendored.joinpath("include", "daqp").iterdir()
            if h.name.endswith(".h")
        ),
        *(f"src/{name}" for name in DAQP_SOURCES),
        "LICENSE",
    ]
    for rel in sorted(daqp_files):
        target = out_dir / "daqp" / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(vendored.joinpath(*rel.split("/")).read_bytes())
    files = (
        *TEMPLATE_FILES,
        CASADI_FILE,
        "lmpc_casadi.h",
        *(f"daqp/{r}" for r in sorted(daqp_files)),
    )
    return GeneratedPackage(out_dir, files, sizes)


def allocator_constants(allocator: ThrustAllocator) -> dict[str, str]:
    """The constants of :class:`~auv_lmpc.allocation.ThrustAllocator` as C literals."""
    null = allocator.null
    one = null.shape[1] == 1
    return {
        "B_PINV": _c_rows(allocator.B_pinv),
        "HAS_NULL_LINE": "1" if one else "0",
        "NULL_VEC": _c_list(null[:, 0] if one else np.zeros(allocator.B.shape[1])),
        "TIKHONOV": _c(allocator.tikhonov),
        "BOX_TOL": _c(BOX_TOL),
        "ATTAIN_TOL": _c(ATTAIN_TOL),
        "KKT_TOL": _c(KKT_TOL),
    }


def memory_bytes(sizes: dict[str, int], pointer_bytes: int = 8) -> int:
    """``sizeof(lmpc_memory)``, computed from the struct's layout in ``lmpc.h`` with C's
    alignment rules: ``pointer_bytes = 8`` for a 64-bit target (LP64: x86-64, aarch64), 4
    for a 32-bit one (ILP32: a Cortex-M); ``double`` and ``long long`` are 8-byte aligned
    on both. Tests compare it with the compiled ``sizeof`` (host) and the static
    instance's ``.bss`` (cross builds).

    Examples
    --------
    >>> sizes = {"N": 1, "NU": 1, "NW": 8, "NP": 16, "SZ_ARG": 1, "SZ_RES": 1, "SZ_IW": 1,
    ...          "SZ_W": 1}
    >>> memory_bytes(sizes), memory_bytes(sizes, pointer_bytes=4)
    (616, 608)
    """
    fields = [
        (8, 8, 3 * sizes["NW"] + sizes["NP"] + 11 * (sizes["N"] + 1) + sizes["NU"] + 2 + 5),
        (4, 4, 3),  # has_w, ready, qp_iter_limit
        (pointer_bytes, pointer_bytes, sizes["SZ_ARG"] + sizes["SZ_RES"]),
        (8, 8, sizes["SZ_IW"]),  # long long
        (8, 8, sizes["SZ_W"] + 1),  # work, row_weight
    ]
    offset = 0
    for size, align, count in fields:
        offset = -(-offset // align) * align + size * count
    return -(-offset // 8) * 8


def daqp_bytes(n: int, n_rows: int) -> int:
    """Bytes DAQP 0.5's ``setup_daqp`` allocates for ``n`` variables (all bounded) and
    ``n_rows`` constraint rows (its ``allocate_daqp_workspace`` and ``setup_daqp_ldp``)."""
    m = n + n_rows
    work = 8 * (5 * (n + 1) + (n + 1) * (n + 2) // 2 + 2 * n) + 4 * (n + 1)
    ldp = 8 * (3 * m + n * n_rows + n * (n + 1) // 2 + n) + 4 * m
    return work + ldp
