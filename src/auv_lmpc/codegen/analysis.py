"""Static bounds of the generated step, from GCC's own call graph: the worst-case stack of
``lmpc_step`` and the proof that it reaches no allocator.

Every source of the package is compiled with ``-fcallgraph-info=su`` (GCC >= 10): for each
function GCC writes its stack frame (``-fstack-usage``) and every call it makes, after
inlining. The generated code makes no indirect calls (CasADi's functions and DAQP call
each other by name), so the graph is complete up to the C library's leaf functions
(``memcpy``, ``sqrt``, ``clock`` ...), which are listed, not counted.

* **stack**: the deepest chain of frames from ``lmpc_step_mem`` (``lmpc_step`` adds its own
  small frame), each recursive call counted once: DAQP recurses while pivoting, so its
  depth is data-dependent; the recursing functions and their frames are reported.
* **no allocation**: no path from ``lmpc_step_mem`` reaches ``malloc``, ``calloc``,
  ``realloc`` or ``free`` once the one guarded call is removed: ``lmpc_daqp_setup`` calls
  DAQP's ``setup_daqp`` (which allocates) only while ``lmpc_daqp_may_allocate`` is set,
  and ``lmpc_init`` clears it (``templates/lmpc_daqp.c``; the run-time test with
  ``--wrap=malloc`` confirms it).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from auv_lmpc.codegen.build import SOURCES, optimisation
from auv_lmpc.codegen.generate import CodegenError

ALLOCATORS = ("malloc", "calloc", "realloc", "free")
GUARDED_CALLS = (("lmpc_daqp_setup", "setup_daqp"),)
"""Calls taken only during ``lmpc_init`` (guarded by ``lmpc_daqp_may_allocate``)."""
ROOT = "lmpc_step_mem"

_NODE = re.compile(r'node: \{ title: "([^"]+)" label: "([^"]*)"')
_EDGE = re.compile(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"')
_FRAME = re.compile(r"(\d+) bytes \(([a-z,]+)\)")


@dataclass(frozen=True)
class CallGraph:
    """Functions (title -> stack frame in bytes, ``None`` for library functions or an
    unbounded frame) and calls (title -> callee titles)."""

    frames: dict[str, int | None]
    calls: dict[str, set[str]]
    defined: set[str]


def parse_callgraph(texts: list[str]) -> CallGraph:
    """Merge GCC's ``.ci`` files (VCG text) into one graph.

    Examples
    --------
    >>> ci = ('node: { title: "f" label: "f\\\\na.c:1:1\\\\n48 bytes (static)" }\\n'
    ...       'node: { title: "g" label: "g\\\\na.c:2:1" shape : ellipse }\\n'
    ...       'edge: { sourcename: "f" targetname: "g" }\\n')
    >>> graph = parse_callgraph([ci])
    >>> graph.frames, graph.calls
    ({'f': 48, 'g': None}, {'f': {'g'}})
    """
    frames: dict[str, int | None] = {}
    calls: dict[str, set[str]] = {}
    defined: set[str] = set()
    for text in texts:
        for title, label in _NODE.findall(text):
            m = _FRAME.search(label)
            if m is not None:
                defined.add(title)
                frames[title] = int(m.group(1)) if m.group(2) != "dynamic" else None
            else:
                frames.setdefault(title, None)
        for source, target in _EDGE.findall(text):
            calls.setdefault(source, set()).add(target)
    return CallGraph(frames, calls, defined)


@dataclass(frozen=True)
class StepAnalysis:
    """What the call graph says about ``lmpc_step``.

    Attributes
    ----------
    compiler, flags : the compile it was read from
    stack_bytes : worst-case stack of ``lmpc_step_mem`` and its callees (bytes) with each
        recursive call counted once; ``None`` if a frame is unbounded
    deepest : the chain of functions that attains it
    recursive : functions that call themselves (directly or not): DAQP's pivoting
        (``add_constraint`` / ``pivot_last``) and branch and bound (``daqp_bnb``, only
        for binary constraints, which the LMPC's QP has none of)
    recursion_frame_bytes : the frames of ``recursive`` summed: a bound of what one more
        level of recursion adds
    library_calls : C library functions called (frames not included in ``stack_bytes``)
    allocator_paths : call chains from ``lmpc_step_mem`` to an allocator without the
        guarded calls (empty: the step cannot allocate)
    guarded_path : a chain to an allocator through a guarded call (DAQP's setup)
    """

    compiler: str
    flags: tuple[str, ...]
    stack_bytes: int | None
    deepest: tuple[str, ...]
    recursive: tuple[str, ...]
    recursion_frame_bytes: int
    library_calls: tuple[str, ...]
    allocator_paths: tuple[tuple[str, ...], ...]
    guarded_path: tuple[str, ...] | None

    def summary(self) -> str:
        """One Markdown paragraph: the stack bound and the allocation proof."""
        target = " ".join((Path(self.compiler).name, *optimisation(self.compiler), *self.flags))
        if self.stack_bytes is None:
            stack = "`lmpc_step_mem`'s stack has no static bound (an unbounded frame)"
        else:
            stack = (
                f"`lmpc_step_mem` needs at most {self.stack_bytes} bytes of stack"
                f" (deepest chain: {' → '.join(self.deepest)})"
            )
            if self.recursive:
                stack += (
                    f", each recursive call counted once; {', '.join(self.recursive)}"
                    f" recurse (DAQP's pivoting), at most {self.recursion_frame_bytes}"
                    " bytes per further level"
                )
        alloc = (
            "no call chain from `lmpc_step_mem` reaches an allocator except through"
            f" {' → '.join(self.guarded_path or ())}, taken only inside `lmpc_init`"
            if not self.allocator_paths
            else "`lmpc_step_mem` can reach an allocator: "
            + "; ".join(" → ".join(p) for p in self.allocator_paths)
        )
        libs = ", ".join(f"`{n}`" for n in self.library_calls)
        return (
            f"{target}, from GCC's call graph (`-fcallgraph-info=su`): {stack}; {alloc}."
            f" C library calls (frames not counted): {libs}."
        )


def _name(title: str) -> str:
    """``file.c:fn.constprop.0`` -> ``fn``."""
    return title.rsplit(":", 1)[-1].split(".", 1)[0]


def _worst_stack(
    graph: CallGraph, root: str
) -> tuple[int | None, tuple[str, ...], tuple[str, ...]]:
    """The deepest chain of frames from ``root`` with each recursive call counted once
    (cycles cut), the chain, and the functions that recurse."""
    memo: dict[str, tuple[int | None, tuple[str, ...]]] = {}
    active: set[str] = set()
    recursive: set[str] = set()

    def visit(node: str) -> tuple[int | None, tuple[str, ...]]:
        if node in memo:
            return memo[node]
        if node not in graph.defined:
            return 0, ()
        active.add(node)
        own = graph.frames.get(node)
        best: tuple[int | None, tuple[str, ...]] = (0, ())
        for callee in sorted(graph.calls.get(node, ())):
            if callee in active:  # a recursive call: its depth has no static bound
                recursive.add(_name(callee))
                continue
            depth, path = visit(callee)
            if depth is None:
                best = (None, path)
                break
            if best[0] is not None and depth > best[0]:
                best = (depth, path)
        active.discard(node)
        total = None if own is None or best[0] is None else own + best[0]
        memo[node] = (total, (_name(node), *best[1]))
        return memo[node]

    depth, chain = visit(root)
    return depth, chain, tuple(sorted(recursive))


def _paths_to(
    graph: CallGraph, root: str, targets: set[str], skip: set[tuple[str, str]]
) -> list[tuple[str, ...]]:
    """One shortest call chain to each reachable target (breadth first)."""
    parent: dict[str, str | None] = {root: None}
    queue = [root]
    found = []
    while queue:
        node = queue.pop(0)
        for callee in sorted(graph.calls.get(node, ())):
            if (_name(node), _name(callee)) in skip or callee in parent:
                continue
            parent[callee] = node
            if _name(callee) in targets:
                chain = [callee]
                while (p := parent[chain[-1]]) is not None:
                    chain.append(p)
                found.append(tuple(_name(c) for c in reversed(chain)))
            else:
                queue.append(callee)
    return found


def analyse_step(folder: Path, compiler: str, flags: tuple[str, ...] = ()) -> StepAnalysis:
    """Bound ``lmpc_step``'s stack and allocations from the call graphs GCC wrote next to
    the objects of ``folder`` (a package, or a cross build's folder, compiled by
    :func:`~auv_lmpc.codegen.build.compile_objects`, which passes ``-fcallgraph-info=su``
    to a GCC that has it).

    Raises
    ------
    CodegenError
        If the objects carry no call graph (another compiler than GCC >= 10).
    """
    texts = []
    for src in SOURCES:
        ci = folder / Path(src).with_suffix(".ci")
        if not ci.exists():
            raise CodegenError(
                f"{compiler} wrote no call graph ({ci.name}): the stack bound needs GCC >= 10"
            )
        texts.append(ci.read_text())
    graph = parse_callgraph(texts)
    if ROOT not in graph.defined:  # pragma: no cover - lmpc.c defines it
        raise CodegenError(f"the call graph has no {ROOT}")
    stack, deepest, recursive = _worst_stack(graph, ROOT)
    reachable = {ROOT}
    queue = [ROOT]
    while queue:
        for callee in graph.calls.get(queue.pop(), ()):
            if callee not in reachable:
                reachable.add(callee)
                queue.append(callee)
    library = sorted({_name(n) for n in reachable if n not in graph.defined} - set(ALLOCATORS))
    free_paths = _paths_to(graph, ROOT, set(ALLOCATORS), set(GUARDED_CALLS))
    guarded = _paths_to(graph, ROOT, set(ALLOCATORS), set())
    frames = {_name(t): f for t, f in graph.frames.items() if t in graph.defined}
    return StepAnalysis(
        compiler=compiler,
        flags=flags,
        stack_bytes=stack,
        deepest=deepest,
        recursive=recursive,
        recursion_frame_bytes=sum(frames.get(n) or 0 for n in recursive),
        library_calls=tuple(library),
        allocator_paths=tuple(free_paths),
        guarded_path=guarded[0] if guarded else None,
    )


__all__ = ["ALLOCATORS", "GUARDED_CALLS", "StepAnalysis", "analyse_step", "parse_callgraph"]
