"""The generated C of the LMPC step (``auv_lmpc.codegen``, ``solver = "rti-c"``): proof of
sameness with the Python real-time iteration, the fallback paths, the package's build.

Reference: the Python RTI controller (``solver = "rti"``, DAQP) on the same closed loop.
The C is generated from the same CasADi functions and sums in the same order, so every
applied thrust must agree within 1e-8 N (the issue's bound; in practice they are equal)
and every status must be equal. Each configuration's C is compiled once (user cache).
"""

from __future__ import annotations

import ctypes
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from auv_lmpc.cli import app
from auv_lmpc.codegen import build as cbuild
from auv_lmpc.codegen.controller import CompiledLMPC
from auv_lmpc.codegen.generate import CodegenError, daqp_bytes, memory_bytes, plant_function
from auv_lmpc.controllers.base import DisturbanceError, StepStatus
from auv_lmpc.scenario import LMPCConfig, Scenario, load_scenario
from auv_lmpc.simulation import SimulationResult, simulate

needs_cc = pytest.mark.skipif(
    cbuild.find_compiler() is None, reason="no C compiler (set CC or install gcc)"
)
TOL = 1e-8  # N, the issue's bound on every applied thrust


def with_solver(sc: Scenario, solver: str) -> Scenario:
    cfg = sc.controller
    assert isinstance(cfg, LMPCConfig)
    qp = cfg.qp.model_copy(update={"solver": "daqp"})
    return sc.model_copy(update={"controller": cfg.model_copy(update={"solver": solver, "qp": qp})})


def closed_loop(sc: Scenario) -> tuple[SimulationResult, Any]:
    ref = sc.build_reference()
    ctrl = sc.build_controller(ref)
    res = simulate(sc.build_plant(), ctrl, ref, state0=sc.initial_state.state, duration=sc.duration)
    return res, ctrl


def held_out() -> Scenario:
    """A scenario of our own: another curve, start, horizon and sampling period."""
    base = load_scenario("case2").controller.model_dump(mode="json")
    ctrl = {**base, "horizon": 10, "sampling_period": 0.1, "thrust_rate_max": 1500.0}
    updates: dict[str, Any] = {
        "name": "held-out",
        "duration": 10.0,
        "reference": {"x": "0.4*t + 0.3*sin(0.3*t)", "y": "1.5*cos(0.2*t)"},
        "initial_state": {"eta": [0.5, 1.0, 0.3], "nu": [0.1, 0.0, 0.0]},
        "controller": ctrl,
    }
    data = load_scenario("case2").model_dump(mode="json", exclude_none=True)
    return Scenario.model_validate({**data, **updates})


@pytest.fixture(scope="module")
def pairs() -> dict[str, tuple[SimulationResult, SimulationResult, Any]]:
    """Python RTI and generated C on case1, case2 (40 s, 200 steps each), held-out, and a
    path reference (a lawnmower B-spline) on another vehicle (BlueROV2, 10 s)."""
    if cbuild.find_compiler() is None:
        pytest.skip("no C compiler (set CC or install gcc)")
    out = {}
    for name, sc in (
        ("case1", load_scenario("case1")),
        ("case2", load_scenario("case2")),
        ("held-out", held_out()),
        (
            "bluerov2-lawnmower",
            load_scenario("bluerov2-lawnmower").model_copy(update={"duration": 10.0}),
        ),
        ("case1-sampled", load_scenario("case1-sampled")),
    ):
        # a deadline no solve reaches: a machine busy with other jobs must not turn a slow
        # Python cold start (up to 200 QPs) into a fallback-deadline the C does not see
        cfg = sc.controller
        assert isinstance(cfg, LMPCConfig)
        sc = sc.model_copy(update={"controller": cfg.model_copy(update={"deadline": 60.0})})
        py, _ = closed_loop(with_solver(sc, "rti"))
        c, ctrl = closed_loop(with_solver(sc, "rti-c"))
        out[name] = (py, c, ctrl)
    return out


@needs_cc
@pytest.mark.parametrize(
    "name", ["case1", "case2", "held-out", "bluerov2-lawnmower", "case1-sampled"]
)
def test_generated_c_applies_the_python_thrusts(pairs: dict[str, Any], name: str) -> None:
    py, c, ctrl = pairs[name]
    assert isinstance(ctrl, CompiledLMPC)
    assert c.commands.shape == py.commands.shape and len(c.status) >= 50
    assert float(np.max(np.abs(c.commands - py.commands))) <= TOL
    assert c.status == py.status
    np.testing.assert_array_equal(c.iterations, py.iterations)
    np.testing.assert_allclose(c.contraction_margin, py.contraction_margin, atol=1e-8)
    np.testing.assert_allclose(c.lyapunov, py.lyapunov, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(c.saturated, py.saturated)
    if name in ("case1", "case2", "held-out"):  # the bounded least squares is exercised
        assert np.nansum(c.saturated) > 0


@needs_cc
def test_sampled_contraction_runs_in_c(pairs: dict[str, Any]) -> None:
    """case1-sampled: the C carries the sampled row (re-linearised per QP) and checks it
    exactly; its margins are those of the sampled form (V at the next sample, in N)."""
    py, c, ctrl = pairs["case1-sampled"]
    assert ctrl.problem.contraction_form == "sampled"
    assert "sampled" in Path(ctrl.library_path.parent / "lmpc.h").read_text()
    optimal = np.array([s is StepStatus.OPTIMAL for s in c.status])
    # the row's curvature and the SQP steps after a failing real-time iteration are in the
    # C too (lmpc_cg_iterate's weight and multiplier, m->row_weight): no step falls back
    # (the linearised row alone fell back at 7 of these 200 steps), and some RTI steps
    # took more than one QP (only the first step starts cold)
    assert optimal.all()
    assert int(np.max(c.iterations[1:])) > 1
    assert "ROW_ITERATIONS = 8" in Path(ctrl.library_path.parent / "lmpc.c").read_text()
    # the applied move never predicts a larger V at the next sample than T_h (up to the
    # check's tolerance), and the C's margins are the Python ones
    assert float(np.nanmin(c.contraction_margin[optimal])) >= -1e-4
    np.testing.assert_array_equal(c.contraction_margin, py.contraction_margin)


@needs_cc
def test_held_out_scenario_exercises_another_horizon_and_period(pairs: dict[str, Any]) -> None:
    _, c, ctrl = pairs["held-out"]
    assert ctrl.problem.horizon == 10 and ctrl.sampling_period == 0.1
    assert len(c.status) == 100
    # the first step starts from the auxiliary roll-out (SQP to convergence), then RTI
    assert c.iterations[0] > 1 and np.all(c.iterations[1:] >= 1)


def estimated_loop(sc: Scenario) -> tuple[SimulationResult, Any]:
    """The closed loop on the scenario's sensors and estimator (as ``auv-lmpc run``)."""
    ref = sc.build_reference()
    ctrl = sc.build_controller(ref)
    res = simulate(
        sc.build_plant(),
        ctrl,
        ref,
        state0=sc.initial_state.state,
        duration=sc.duration,
        feedback=sc.build_feedback(),
    )
    return res, ctrl


@needs_cc
def test_offset_free_in_c_applies_the_python_thrusts() -> None:
    """case1-current-ekf (10 s): the EKF's current and force bias reach the generated law
    and predictor (lmpc_set_disturbance) each step; thrusts and statuses as in Python."""
    sc = load_scenario("case1-current-ekf").model_copy(update={"duration": 10.0})
    cfg = sc.controller
    assert isinstance(cfg, LMPCConfig) and cfg.offset_free
    # the scenario's integral action is kept: rti-c applies it around the C step
    assert cfg.integral_time is not None
    update = {"deadline": 60.0}
    sc = sc.model_copy(update={"controller": cfg.model_copy(update=update)})
    py, _ = estimated_loop(with_solver(sc, "rti"))
    c, ctrl = estimated_loop(with_solver(sc, "rti-c"))
    assert isinstance(ctrl, CompiledLMPC) and ctrl.offset_free
    assert len(c.status) == 50
    assert float(np.max(np.abs(c.commands - py.commands))) <= TOL
    assert c.status == py.status
    np.testing.assert_allclose(c.contraction_margin, py.contraction_margin, atol=1e-8)
    # the estimate is in use: a current of about 0.25 m/s and a few N of bias
    d = ctrl.disturbance
    assert d is not None and np.hypot(d[0], d[1]) > 0.1
    # without the estimate (the nominal controller) the thrusts differ by far more
    nominal = sc.model_copy(
        update={"controller": sc.controller.model_copy(update={"offset_free": False})}
    )
    plain, _ = estimated_loop(with_solver(nominal, "rti"))
    assert float(np.max(np.abs(plain.commands - c.commands))) > 1.0
    # a non-finite disturbance is refused by the C (the previous one is kept) and by Python
    bad = np.array([np.nan, 0.0, 0.0, 0.0, 0.0])
    as_ptr = bad.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
    assert ctrl._lib.lmpc_set_disturbance_mem(ctrl._mem_ptr, as_ptr) == -1
    with pytest.raises(DisturbanceError, match="V_x = nan is not finite"):
        ctrl.set_disturbance(bad)


@pytest.fixture(scope="module")
def controller() -> CompiledLMPC:
    if cbuild.find_compiler() is None:
        pytest.skip("no C compiler (set CC or install gcc)")
    ctrl = with_solver(load_scenario("case1"), "rti-c").build_controller()
    assert isinstance(ctrl, CompiledLMPC)
    return ctrl


def python_rti(sc: Scenario) -> Any:
    return with_solver(sc, "rti").build_controller()


@needs_cc
def test_forced_qp_failure_applies_T_h_with_a_solver_fallback(controller: CompiledLMPC) -> None:
    sc = load_scenario("case1")
    x = sc.initial_state.state
    py = python_rti(sc)
    py.reset(0.0, x, np.zeros(4))
    T_h = py.prepare(0.0, x).T_h
    controller.reset(0.0, x, np.zeros(4))
    controller.set_qp_iteration_limit(-1)  # DAQP may not iterate: every QP fails
    try:
        step = controller.step(0.0, x)
    finally:
        controller.set_qp_iteration_limit(0)
    assert step.status is StepStatus.FALLBACK_SOLVER
    assert "QP solve failed" in step.solver_message
    np.testing.assert_array_equal(step.command, T_h)
    assert step.contraction_margin == 0.0
    # with the limit lifted the next step solves again
    assert controller.step(0.2, x).status is StepStatus.OPTIMAL


@needs_cc
def test_nan_state_gives_an_admissible_thrust_and_an_error_status(
    controller: CompiledLMPC,
) -> None:
    sc = load_scenario("case1")
    x = sc.initial_state.state
    T_prev = np.array([150.0, -80.0, 600.0, 20.0])  # outside the thrust box
    controller.reset(0.0, x, T_prev)
    bad = x.copy()
    bad[3] = np.nan
    step = controller.step(0.0, bad)
    assert step.status is StepStatus.FALLBACK_SOLVER
    assert "non-finite" in step.solver_message
    assert np.all(np.isfinite(step.command))
    assert controller.limits.admissible(step.command, T_prev)
    py = python_rti(sc)
    py.reset(0.0, x, T_prev)
    np.testing.assert_array_equal(step.command, py.prepare(0.0, bad).T_h)  # nearest zero
    np.testing.assert_array_equal(step.command, [0.0, 0.0, 300.0, 0.0])
    assert step.extras["saturated"] == 1.0
    recovered = controller.step(0.2, x)
    assert recovered.status is StepStatus.OPTIMAL
    assert controller.limits.admissible(recovered.command, step.command)


def test_rti_c_without_a_compiler_refuses(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setattr(cbuild, "find_compiler", lambda: None)
    sc = with_solver(load_scenario("case1"), "rti-c")
    with pytest.raises(CodegenError, match="needs a C compiler"):
        sc.build_controller()
    path = tmp_path / "c.toml"
    text = (Path(__file__).parents[1] / "src/auv_lmpc/data/scenarios/case1.toml").read_text()
    path.write_text(text.replace('kind = "lmpc"', 'kind = "lmpc"\nsolver = "rti-c"'))
    result = CliRunner().invoke(app, ["run", str(path), "--out", str(tmp_path / "out")])
    assert result.exit_code == 2, result.output
    assert "needs a C compiler" in result.output
    assert "Traceback" not in result.output


def test_rti_c_refuses_what_the_c_does_not_implement() -> None:
    sc = load_scenario("case1")
    cfg = sc.controller
    assert isinstance(cfg, LMPCConfig)
    hpipm = cfg.model_copy(
        update={"solver": "rti-c", "qp": cfg.qp.model_copy(update={"solver": "hpipm"})}
    )
    with pytest.raises(CodegenError, match="qp.solver"):
        hpipm.build(sc.vehicle_params, sc.build_reference())
    zero_r = cfg.model_copy(update={"solver": "rti-c", "R": (1e-4, 0.0, 1e-4, 1e-4)})
    with pytest.raises(CodegenError, match="controller.R"):
        zero_r.build(sc.vehicle_params, sc.build_reference())


@pytest.fixture(scope="module")
def package(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """case1's C package written by the CLI and built with example_main."""
    if cbuild.find_compiler() is None:
        pytest.skip("no C compiler (set CC or install gcc)")
    out = tmp_path_factory.mktemp("codegen") / "case1-c"
    result = CliRunner().invoke(app, ["codegen", "case1", "--out", str(out), "--build"])
    assert result.exit_code == 0, result.output
    return out


@needs_cc
def test_codegen_writes_a_self_contained_package(package: Path) -> None:
    for name in (
        "lmpc.h",
        "lmpc.c",
        "lmpc_casadi.c",
        "lmpc_daqp.c",
        "example_main.c",
        "Makefile",
        "CMakeLists.txt",
        "README.md",
        "daqp/LICENSE",
        "daqp/include/daqp/api.h",
        "daqp/src/api.c",
        "daqp/src/daqp.c",
    ):
        assert (package / name).is_file(), name
    header = (package / "lmpc.h").read_text()
    for api in ("int lmpc_init(void)", "int lmpc_reset(", "int lmpc_step(", "lmpc_memory"):
        assert api in header
    # lmpc_step's own code calls no allocator
    body = (package / "lmpc.c").read_text()
    assert "malloc" not in body and "calloc" not in body
    readme = (package / "README.md").read_text()
    assert "ROS 2" in readme and "RTOS" in readme and "Memory" in readme
    assert "## Timings measured when generated" in readme and " µs, p95 " in readme


@needs_cc
def test_example_csv_agrees_with_the_python_closed_loop(package: Path) -> None:
    csv = np.genfromtxt(package / "trajectory.csv", delimiter=",", names=True)
    assert csv.size == 200
    sc = load_scenario("case1")
    ctrl = python_rti(sc)
    problem = ctrl.problem
    plant = plant_function(problem)
    x = sc.initial_state.state.copy()
    ctrl.reset(0.0, x, np.zeros(4))
    for k in range(csv.size):
        row = csv[k]
        state = np.array([row[n] for n in ("x", "y", "psi", "u", "v", "r")])
        assert float(np.max(np.abs(state - x))) <= 1e-8, k
        step = ctrl.step(0.2 * k, x)
        T_c = np.array([row[f"T{i}"] for i in range(1, 5)])
        assert float(np.max(np.abs(T_c - step.command))) <= TOL, k
        assert int(row["status"]) == [
            StepStatus.OPTIMAL,
            StepStatus.FALLBACK_SOLVER,
            StepStatus.FALLBACK_INFEASIBLE,
        ].index(step.status)
        x = np.asarray(plant(x, step.command)).reshape(-1)


def _malloc_counter(package: Path, cc: str) -> str:
    """A driver linked with ``--wrap=malloc``: mallocs during init and during 50 steps."""
    src = package / "count_malloc.c"
    src.write_text(
        """
#include <stddef.h>
#include <stdio.h>
#include "lmpc.h"
void* __real_malloc(size_t n);
void* __real_calloc(size_t n, size_t k);
static long count = 0, bytes = 0;
void* __wrap_malloc(size_t n) { count++; bytes += (long)n; return __real_malloc(n); }
void* __wrap_calloc(size_t n, size_t k) {
    count++;
    bytes += (long)(n * k);
    return __real_calloc(n, k);
}
int main(void) {
    double x[6] = {0.0, -0.5, 1.5707963267948966, 0.0, 0.0, 0.0}, T0[LMPC_NU] = {0};
    lmpc_output out;
    long k, init, init_bytes;
    lmpc_init();
    init = count;
    init_bytes = bytes;
    lmpc_reset(0.0, x, T0);
    for (k = 0; k < 50; k++) lmpc_step(0.2 * k, x, &out);
    printf("%ld %ld %ld\\n", init, count - init, init_bytes);
    return 0;
}
"""
    )
    objs = cbuild.compile_objects(package, cc, reuse=True)
    exe = package / "count_malloc"
    subprocess.run(
        [
            cc,
            "-std=c99",
            "-O2",
            str(src),
            *(str(o) for o in objs),
            "-lm",
            "-Wl,--wrap=malloc,--wrap=calloc",
            "-I",
            str(package),
            "-o",
            str(exe),
        ],
        check=True,
        capture_output=True,
    )
    return subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout


@needs_cc
def test_lmpc_step_allocates_nothing(package: Path) -> None:
    cc = cbuild.require_compiler()
    init, steps, init_bytes = (int(v) for v in _malloc_counter(package, cc).split())
    assert init > 0  # DAQP's workspace, once, in lmpc_init
    assert steps == 0
    sizes = header_sizes(package)
    assert init_bytes == daqp_bytes(sizes["NZ"], sizes["NA"]) == sizes["DAQP_WORKSPACE_BYTES"]


def header_sizes(package: Path) -> dict[str, int]:
    """The ``LMPC_*`` sizes ``lmpc.h`` defines (``N``, ``NU``, ``NW``, ``SZ_W`` ...)."""
    text = (package / "lmpc.h").read_text()
    return {k: int(v) for k, v in re.findall(r"#define LMPC_([A-Z_0-9]+) (\d+)\b", text)}


@needs_cc
def test_stated_memory_is_the_compiled_size(package: Path) -> None:
    """The README's static memory is computed, and equals the compiled sizeof."""
    import ctypes

    sizes = header_sizes(package)
    lib = ctypes.CDLL(str(package / "liblmpc.so"))
    assert lib.lmpc_memory_size() == memory_bytes(sizes) == sizes["MEMORY_BYTES_LP64"]
    readme = (package / "README.md").read_text()
    assert f"| {memory_bytes(sizes)} |" in readme
    assert f"| {memory_bytes(sizes, pointer_bytes=4)} |" in readme


ALLOCATORS = {"malloc", "calloc", "realloc", "free"}
STDIO = {"printf", "fprintf", "puts", "putchar", "fopen", "fwrite", "stdout", "stderr"}


def undefined_symbols(obj: Path, nm: str = "nm") -> set[str]:
    out = subprocess.run([nm, "-u", str(obj)], check=True, capture_output=True, text=True)
    return {line.split()[-1] for line in out.stdout.splitlines() if line.strip()}


@needs_cc
def test_only_daqps_setup_object_references_an_allocator(package: Path) -> None:
    """``nm``: the step's objects (``lmpc.o``, the DAQP glue, CasADi's functions) reference
    no allocator; of DAQP only ``api.o`` does (``setup_daqp``, run once by ``lmpc_init``:
    the ``--wrap=malloc`` test above counts the calls at run time)."""
    if shutil.which("nm") is None:
        pytest.skip("no nm (binutils)")
    objs = cbuild.compile_objects(package, cbuild.require_compiler(), reuse=True)
    referencing = {str(o.relative_to(package)) for o in objs if undefined_symbols(o) & ALLOCATORS}
    assert referencing == {"daqp/src/api.o"}
    assert "malloc" not in (package / "lmpc.c").read_text()


needs_callgraph = pytest.mark.skipif(
    cbuild.find_compiler() is None or not cbuild.callgraph_flags(cbuild.find_compiler() or ""),
    reason="the static bounds need GCC >= 10 (-fcallgraph-info)",
)


@needs_callgraph
def test_call_graph_proves_the_step_reaches_no_allocator(package: Path) -> None:
    """GCC's call graph of the built package: from lmpc_step_mem the allocators are reached
    only through DAQP's setup (the guarded first call, made by lmpc_init), and the stack has
    a static bound, which the README states."""
    from auv_lmpc.codegen.analysis import analyse_step

    result = analyse_step(package, cbuild.require_compiler())
    assert result.allocator_paths == ()
    assert result.guarded_path is not None
    assert result.guarded_path[0] == "lmpc_step_mem" and result.guarded_path[-1] == "malloc"
    assert ("lmpc_daqp_setup", "setup_daqp") in zip(
        result.guarded_path, result.guarded_path[1:], strict=False
    )
    assert result.stack_bytes is not None and 1_000 < result.stack_bytes < 64_000
    assert result.deepest[0] == "lmpc_step_mem"
    assert set(result.recursive) <= {"add_constraint", "pivot_last", "daqp_bnb", "process_node"}
    assert "clock" in result.library_calls and "malloc" not in result.library_calls
    readme = (package / "README.md").read_text()
    assert f"at most {result.stack_bytes} bytes of stack" in readme


@pytest.fixture(scope="module")
def cross_sizes(package: Path) -> dict[str, cbuild.CodeSize]:
    """The package built by every installed cross compiler, the builds run side by side."""
    from concurrent.futures import ThreadPoolExecutor

    found = cbuild.available_cross_compilers()
    with ThreadPoolExecutor(max_workers=max(1, len(found))) as pool:
        sizes = list(pool.map(lambda cc: cbuild.cross_build(package, cc), found))
    return dict(zip(found, sizes, strict=True))


@pytest.mark.parametrize("compiler", cbuild.CROSS_COMPILERS)
def test_cross_build_reports_code_size(
    package: Path, cross_sizes: dict[str, cbuild.CodeSize], compiler: str
) -> None:
    """The package, DAQP included, compiles for aarch64 Linux and for a bare-metal
    Cortex-M7 (hard double-precision FPU); ``lmpc.c`` uses no stdio there."""
    if compiler not in cross_sizes:
        pytest.skip(f"no {compiler} (apt-get install gcc-aarch64-linux-gnu / gcc-arm-none-eabi)")
    size = cross_sizes[compiler]
    assert size.text > 10_000 and size.bss > 0 and size.daqp_text > 5_000
    assert set(cbuild.CONTROLLER_OBJECTS) <= set(size.per_object)
    assert "daqp/src/daqp.o" in size.per_object
    assert size.bss == sum(size.per_object[o][2] for o in cbuild.CONTROLLER_OBJECTS)
    nm = compiler.removesuffix("gcc") + "nm"
    if shutil.which(nm):
        assert not undefined_symbols(size.folder / "lmpc.o", nm) & (STDIO | ALLOCATORS)
    # the static default instance is the .bss of lmpc.o: the README's computed size
    pointer_bytes = 4 if compiler.startswith("arm-none-eabi") else 8
    assert size.per_object["lmpc.o"][2] == memory_bytes(header_sizes(package), pointer_bytes)
    if compiler.startswith("arm-none-eabi"):
        assert size.flags == cbuild.CORTEX_M7
    if cbuild.callgraph_flags(compiler):  # the static bounds hold on the target too
        from auv_lmpc.codegen.analysis import analyse_step

        result = analyse_step(size.folder, compiler, size.flags)
        assert result.allocator_paths == () and result.stack_bytes is not None


@pytest.mark.skipif(
    shutil.which("aarch64-linux-gnu-gcc") is None or shutil.which("qemu-aarch64") is None,
    reason="needs aarch64-linux-gnu-gcc and qemu-aarch64 (apt-get install "
    "gcc-aarch64-linux-gnu qemu-user)",
)
def test_aarch64_example_under_qemu_writes_the_x86_trajectory(
    package: Path, cross_sizes: dict[str, cbuild.CodeSize]
) -> None:
    """The aarch64 build of example_main, run under qemu-aarch64, computes the closed loop
    of the host build: every column but the step times agrees to 1e-8."""
    exe = cbuild.cross_example(package, "aarch64-linux-gnu-gcc")
    proc = subprocess.run(
        ["qemu-aarch64", str(exe), "40"], cwd=exe.parent, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    host = cbuild.run_example(package, steps=40, repeats=1, initial_state=None)
    a = np.genfromtxt(proc.stdout.splitlines(), delimiter=",", names=True)
    b = np.genfromtxt(host.csv.splitlines(), delimiter=",", names=True)
    assert a.size == b.size == 40
    for name in a.dtype.names or ():
        if name != "step_us":
            np.testing.assert_allclose(a[name], b[name], rtol=0, atol=1e-8, err_msg=name)


@needs_cc
def test_bench_times_rti_c_from_the_c_driver(package: Path) -> None:
    timing = cbuild.run_example(package, steps=20, repeats=3)
    assert timing.steps == 60 and timing.fallbacks == 0
    assert 0 < timing.median_us <= timing.p95_us <= timing.max_us
    assert timing.csv.count("\n") == 21  # header + the first run's 20 rows


def test_settings_the_c_does_not_know_are_refused() -> None:
    """A setting added to the Python controller later is refused by rti-c, not ignored."""
    from pydantic import Field

    from auv_lmpc.codegen.controller import check_config

    class Later(LMPCConfig):
        deadline_ms: float | None = Field(default=None)

    cfg = load_scenario("case1").controller.model_dump()
    check_config(Later(**cfg))  # at its default: fine
    with pytest.raises(CodegenError, match="controller.deadline_ms = 5.0"):
        check_config(Later(**cfg, deadline_ms=5.0))


@needs_cc
def test_deadline_in_c_falls_back_to_T_h() -> None:
    """A deadline no solve can meet (1 ns of CPU time): every step falls back with
    fallback-deadline and applies T_h, in C as in Python."""
    from auv_lmpc.codegen.generate import CodegenOptions

    sc = load_scenario("case1")
    cfg = sc.controller
    assert isinstance(cfg, LMPCConfig)
    problem = cfg.problem(sc.vehicle_params, sc.build_reference())
    ctrl = CompiledLMPC(problem, options=CodegenOptions(deadline=1e-9))
    x = sc.initial_state.state
    ctrl.reset(0.0, x, np.zeros(4))
    py = python_rti(sc)
    py.reset(0.0, x, np.zeros(4))
    T_h = py.prepare(0.0, x).T_h
    step = ctrl.step(0.0, x)
    assert step.status is StepStatus.FALLBACK_DEADLINE
    assert step.deadline_s == 1e-9 and step.compute_time_s is not None
    np.testing.assert_array_equal(step.command, T_h)
