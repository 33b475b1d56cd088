"""Compile a generated C package: the shared library Python loads, the example program, a
cross build, and the cache that builds each configuration once.

Every build uses the flags the package's ``Makefile`` uses (``-std=c99 -O3 -Wall -Wextra
-Werror``; CasADi's generated file with :data:`~auv_lmpc.codegen.generate.CASADI_WARNING_FLAGS`
added), calling the compiler directly so that no ``make`` is needed; cross builds, measured
for code size, use ``-O2`` (:func:`optimisation`).
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import shutil
import subprocess
import tempfile
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import casadi as ca

import auv_lmpc
from auv_lmpc.codegen.generate import (
    CASADI_FILE,
    CASADI_WARNING_FLAGS,
    DAQP_SOURCES,
    DAQP_WARNING_FLAGS,
    TEMPLATE_FILES,
    CodegenError,
    daqp_sources,
)

WARN = ("-std=c99", "-Wall", "-Wextra", "-Werror")
OPT = ("-O3",)
"""Optimisation of host builds (the shared library, ``example_main``): the same bits as
``-O2`` (``-std=c99`` allows no fused multiply-adds) and a faster step
(``docs/embedded.md``)."""
CROSS_OPT = ("-O2",)
"""Optimisation of cross builds (:func:`cross_build`): their code size is what is reported."""
SOURCES = ("lmpc.c", "lmpc_daqp.c", CASADI_FILE, *(f"daqp/src/{n}" for n in DAQP_SOURCES))
"""Every C source of the controller (the example program aside): the step, the DAQP
glue, CasADi's functions and DAQP itself."""
CONTROLLER_OBJECTS = ("lmpc.o", "lmpc_daqp.o", "lmpc_casadi.o")
CORTEX_M7 = ("-mcpu=cortex-m7", "-mfpu=fpv5-d16", "-mfloat-abi=hard", "-mthumb")
CROSS_COMPILERS = ("aarch64-linux-gnu-gcc", "arm-none-eabi-gcc")
"""Cross compilers :func:`cross_build` knows (bare-metal ``arm-none-eabi`` for a
Cortex-M7 with its double-precision FPU: :data:`CORTEX_M7`)."""


def optimisation(compiler: str) -> tuple[str, ...]:
    """The optimisation flags a build with ``compiler`` uses: :data:`CROSS_OPT` for one of
    :data:`CROSS_COMPILERS`, else :data:`OPT`.

    Examples
    --------
    >>> optimisation("gcc"), optimisation("/usr/bin/arm-none-eabi-gcc")
    (('-O3',), ('-O2',))
    """
    return CROSS_OPT if Path(compiler).name in CROSS_COMPILERS else OPT


def find_compiler() -> str | None:
    """The C compiler (``$CC``, else ``cc`` or ``gcc`` on the path), or ``None``."""
    cc = os.environ.get("CC")
    for name in (cc, "cc", "gcc"):
        if name and (path := shutil.which(name)):
            return path
    return None


def require_compiler() -> str:
    """The C compiler, or :class:`CodegenError` saying how to get one."""
    cc = find_compiler()
    if cc is None:
        raise CodegenError(
            'controller.solver = "rti-c" needs a C compiler to build the generated controller '
            "and none was found (set CC, or install gcc: apt-get install gcc); use "
            'solver = "rti" for the same controller in Python'
        )
    return cc


def _run(cmd: list[str], cwd: Path) -> None:
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise CodegenError(
            f"building the generated C failed: {' '.join(cmd)}\n{proc.stderr.strip()[:2000]}"
        )


def compile_objects(
    package: Path, cc: str, *, extra: tuple[str, ...] = (), pic: bool = True, reuse: bool = False
) -> list[Path]:
    """Compile the package's controller sources (:data:`SOURCES`) to object files next to
    them (with ``reuse``, object files newer than their source are kept)."""
    jobs: list[tuple[list[str], Path]] = []
    objects = []
    for src in SOURCES:
        obj = package / Path(src).with_suffix(".o")
        objects.append(obj)
        if reuse and obj.exists() and obj.stat().st_mtime >= (package / src).stat().st_mtime:
            continue
        flags = list(WARN) + list(optimisation(cc)) + list(extra) + list(callgraph_flags(cc))
        if src == CASADI_FILE:
            flags += CASADI_WARNING_FLAGS.split()
        if src.startswith("daqp/"):
            flags += [*DAQP_WARNING_FLAGS.split(), "-Idaqp/include/daqp"]
        if pic:
            flags.append("-fPIC")
        jobs.append(
            ([cc, *flags, "-Idaqp/include", "-c", src, "-o", str(obj.relative_to(package))], obj)
        )
    # the files compile side by side (CasADi's, by far the largest, first)
    jobs.sort(key=lambda job: CASADI_FILE not in job[0])
    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        list(pool.map(lambda job: _run(job[0], package), jobs))
    return objects


@functools.cache
def callgraph_flags(cc: str) -> tuple[str, ...]:
    """``("-fcallgraph-info=su",)`` if ``cc`` is a GCC that writes call graphs with stack
    frames (>= 10: :mod:`~auv_lmpc.codegen.analysis` reads them), else ``()``. The flag
    changes no generated code."""
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "probe.c").write_text("int f(void) { return 0; }\n")
        probe = subprocess.run(
            [cc, "-fcallgraph-info=su", "-c", "probe.c", "-o", "probe.o"],
            capture_output=True,
            check=False,
            cwd=tmp,
        )
    return ("-fcallgraph-info=su",) if probe.returncode == 0 else ()


def _names(package: Path, objects: Sequence[Path]) -> list[str]:
    return [str(o.relative_to(package)) for o in objects]


def build_shared(package: Path, cc: str | None = None) -> Path:
    """``liblmpc.so`` of the package (DAQP compiled in)."""
    cc = cc or require_compiler()
    objs = compile_objects(package, cc, reuse=True)
    lib = package / "liblmpc.so"
    _run([cc, "-shared", *_names(package, objs), "-lm", "-o", lib.name], package)
    return lib


def build_example(
    package: Path, cc: str | None = None, *, extra: tuple[str, ...] = (), name: str = "example_main"
) -> Path:
    """``example_main`` of the package (the closed loop against the RK4 plant); ``extra``
    flags for every compile and the link (e.g. ``-static`` for a cross build)."""
    cc = cc or require_compiler()
    objs = compile_objects(package, cc, extra=extra, reuse=True, pic=not extra)
    exe = package / name
    tmp = package / f"{name}.{os.getpid()}.tmp"
    _run(
        [
            cc,
            *WARN,
            *optimisation(cc),
            *extra,
            "-Idaqp/include",
            "example_main.c",
            *_names(package, objs),
            "-lm",
            "-o",
            tmp.name,
        ],
        package,
    )
    tmp.replace(exe)
    return exe


@dataclass(frozen=True)
class CodeSize:
    """Section sizes (bytes) of the controller's objects for one target, from ``size``.

    Attributes
    ----------
    compiler : the cross compiler
    flags : the target flags used (besides ``-std=c99 -O2 -Wall ...``, :data:`CROSS_OPT`)
    text, data, bss : summed over the controller's own objects (:data:`CONTROLLER_OBJECTS`:
        the step, the DAQP glue, CasADi's functions)
    daqp_text, daqp_data, daqp_bss : summed over DAQP's objects (``daqp/src/*.o``)
    per_object : ``{object: (text, data, bss)}``, object paths relative to the build folder
    folder : the build folder (``cross-<compiler>`` inside the package)
    """

    compiler: str
    flags: tuple[str, ...]
    text: int
    data: int
    bss: int
    daqp_text: int
    daqp_data: int
    daqp_bss: int
    per_object: dict[str, tuple[int, int, int]]
    folder: Path


def available_cross_compilers() -> list[str]:
    """Those of :data:`CROSS_COMPILERS` on the path."""
    return [name for name in CROSS_COMPILERS if shutil.which(name)]


def available_cross_compiler() -> str | None:
    """The first of :data:`CROSS_COMPILERS` on the path, or ``None``."""
    found = available_cross_compilers()
    return found[0] if found else None


def target_flags(compiler: str) -> tuple[str, ...]:
    """Target flags of a cross compiler: :data:`CORTEX_M7` for bare-metal ``arm-none-eabi``,
    none otherwise.

    Examples
    --------
    >>> target_flags("arm-none-eabi-gcc")[:2]
    ('-mcpu=cortex-m7', '-mfpu=fpv5-d16')
    >>> target_flags("aarch64-linux-gnu-gcc")
    ()
    """
    return CORTEX_M7 if "none-eabi" in Path(compiler).name else ()


def _cross_folder(package: Path, cc: str) -> Path:
    """A copy of the package's sources in ``cross-<cc>`` (objects of another target must
    not overwrite the host's)."""
    target = package / f"cross-{Path(cc).name}"
    target.mkdir(exist_ok=True)
    for name in (*SOURCES, "lmpc.h", "lmpc_casadi.h", "lmpc_daqp.h", "example_main.c"):
        dst = target / name
        if not dst.exists() or dst.read_bytes() != (package / name).read_bytes():
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(package / name, dst)  # unchanged sources keep their objects
    shutil.copytree(package / "daqp" / "include", target / "daqp" / "include", dirs_exist_ok=True)
    return target


def size_tool(compiler: str) -> str:
    """The binutils ``size`` of a (cross) compiler's target."""
    tool = shutil.which(compiler.removesuffix("gcc") + "size") or shutil.which("size")
    if tool is None:
        raise CodegenError("no 'size' tool found next to the cross compiler (binutils)")
    return tool


def cross_build(package: Path, compiler: str | None = None) -> CodeSize:
    """Compile every controller source (DAQP included) with a cross compiler and measure
    the objects' size.

    Raises
    ------
    CodegenError
        If no cross compiler is installed (``apt-get install gcc-aarch64-linux-gnu`` or
        ``gcc-arm-none-eabi``), or the build fails.
    """
    cc = compiler or available_cross_compiler()
    if cc is None:
        raise CodegenError(
            "no cross compiler found (tried "
            + ", ".join(CROSS_COMPILERS)
            + "); install one, e.g. apt-get install gcc-aarch64-linux-gnu"
        )
    extra = target_flags(cc)
    target = _cross_folder(package, cc)
    objs = compile_objects(target, cc, extra=extra, pic=False, reuse=True)
    tool = size_tool(cc)
    per: dict[str, tuple[int, int, int]] = {}
    for obj in objs:
        out = subprocess.run([tool, str(obj)], capture_output=True, text=True, check=True).stdout
        fields = out.splitlines()[-1].split()
        per[str(obj.relative_to(target))] = (int(fields[0]), int(fields[1]), int(fields[2]))
    own = [v for k, v in per.items() if k in CONTROLLER_OBJECTS]
    daqp = [v for k, v in per.items() if k not in CONTROLLER_OBJECTS]
    return CodeSize(
        compiler=cc,
        flags=extra,
        text=sum(v[0] for v in own),
        data=sum(v[1] for v in own),
        bss=sum(v[2] for v in own),
        daqp_text=sum(v[0] for v in daqp),
        daqp_data=sum(v[1] for v in daqp),
        daqp_bss=sum(v[2] for v in daqp),
        per_object=per,
        folder=target,
    )


def cross_example(package: Path, compiler: str) -> Path:
    """``example_main`` linked statically for a hosted cross target (``aarch64-linux-gnu``),
    to run under ``qemu-aarch64``; after :func:`cross_build` with the same compiler."""
    if target_flags(compiler):
        raise CodegenError(f"{compiler}: a bare-metal target has no hosted example program")
    return build_example(_cross_folder(package, compiler), compiler, extra=("-static",))


def cache_root() -> Path:
    """Where compiled controllers are cached (``$XDG_CACHE_HOME/auv-lmpc/rti-c``)."""
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return base / "auv-lmpc" / "rti-c"


def template_digest() -> str:
    """A hash of the templates and of every Python source of the package (the code the C
    is generated from): a change of either rebuilds every cached controller."""
    h = hashlib.sha256()
    folder = resources.files("auv_lmpc.codegen") / "templates"
    for name in TEMPLATE_FILES:
        h.update((folder / name).read_bytes())
    for name in DAQP_SOURCES:
        h.update(daqp_sources().joinpath("src", name).read_bytes())
    root = Path(auv_lmpc.__file__).parent
    for src in sorted(root.rglob("*.py")):
        h.update(src.relative_to(root).as_posix().encode())
        h.update(src.read_bytes())
    return h.hexdigest()[:16]


def cache_key(description: dict[str, object]) -> str:
    """The cache key of a controller: its description (the scenario's controller
    section, reference and vehicle), the package and CasADi versions, the templates and
    the package's sources."""
    payload = {
        "description": description,
        "auv_lmpc": auv_lmpc.__version__,
        "casadi": ca.CasadiMeta.version(),
        "templates": template_digest(),
    }
    text = json.dumps(payload, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


@dataclass(frozen=True)
class ExampleTiming:
    """``example_main``'s step-time statistics (µs) and its trajectory CSV."""

    steps: int
    median_us: float
    p95_us: float
    p99_us: float
    max_us: float
    mean_us: float
    fallbacks: int
    csv: str


def run_example(
    package: Path,
    *,
    steps: int | None = None,
    repeats: int = 1,
    initial_state: Sequence[float] | None = None,
) -> ExampleTiming:
    """Run the built ``example_main`` (``steps`` closed-loop steps, ``repeats`` runs, from
    ``initial_state`` or the state it was generated with)."""
    import re

    exe = (package / "example_main").resolve()
    args = [str(exe)] + ([] if steps is None else [str(steps)])
    if repeats != 1 or initial_state is not None:
        if steps is None:
            raise ValueError("run_example: give steps together with repeats or initial_state")
        args.append(str(repeats))
    if initial_state is not None:
        args += [repr(float(v)) for v in initial_state]
    proc = subprocess.run(args, cwd=package, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise CodegenError(f"example_main failed: {proc.stderr.strip()[:500]}")
    m = re.search(
        r"over (\d+) steps .*median ([\d.]+) us, p95 ([\d.]+) us, p99 ([\d.]+) us, "
        r"max ([\d.]+) us, mean ([\d.]+) us; fallbacks (\d+)",
        proc.stderr,
    )
    if m is None:  # pragma: no cover - the template prints this line
        raise CodegenError(f"example_main printed no timing: {proc.stderr[:300]}")
    return ExampleTiming(
        steps=int(m.group(1)),
        median_us=float(m.group(2)),
        p95_us=float(m.group(3)),
        p99_us=float(m.group(4)),
        max_us=float(m.group(5)),
        mean_us=float(m.group(6)),
        fallbacks=int(m.group(7)),
        csv=proc.stdout,
    )
