"""Figures in the style of the seed's Figs. 2–7 (reference black, vehicle red).

Each function takes one or more results so that the same figure overlays several
controllers in a comparison. Figures are written with the non-interactive Agg backend.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from auv_lmpc.limits import InputLimits  # noqa: E402
from auv_lmpc.simulation import SimulationResult  # noqa: E402

PALETTE = ("tab:red", "tab:blue", "tab:green", "tab:orange", "tab:purple", "tab:brown")
INPUT_UNITS = {"T": "N", "u": "m/s", "r": "rad/s"}


def _colors(n: int, colors: Sequence[str] | None) -> list[str]:
    return list(colors) if colors is not None else [PALETTE[i % len(PALETTE)] for i in range(n)]


def plot_trajectory(
    results: Sequence[SimulationResult], path: Path, *, colors: Sequence[str] | None = None,
    title: str | None = None,
) -> None:
    """The path in the x–y plane (seed Figs. 2 and 5)."""
    cols = _colors(len(results), colors)
    fig, ax = plt.subplots(figsize=(6.4, 5.0))
    ref = results[0].reference
    t_fine = np.linspace(results[0].t[0], results[0].t[-1], 2000)
    ax.plot(np.interp(t_fine, ref.t, ref.eta_d[:, 0]), np.interp(t_fine, ref.t, ref.eta_d[:, 1]),
            color="black", lw=1.6, label="reference")
    for res, col in zip(results, cols, strict=True):
        ax.plot(res.states[:, 0], res.states[:, 1], color=col, lw=1.3, label=res.controller)
        ax.plot(res.states[0, 0], res.states[0, 1], "o", color=col, ms=5)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best")
    ax.set_title(title or "AUV trajectory in the X–Y plane")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def plot_tracking_error(
    results: Sequence[SimulationResult], path: Path, *, colors: Sequence[str] | None = None,
    title: str | None = None,
) -> None:
    """Errors ``x - x_d``, ``y - y_d``, ``psi - psi_d`` over time (seed Figs. 3 and 6)."""
    cols = _colors(len(results), colors)
    fig, axes = plt.subplots(3, 1, figsize=(6.4, 6.0), sharex=True)
    labels = ("x − x_d (m)", "y − y_d (m)", "ψ − ψ_d (rad)")
    for res, col in zip(results, cols, strict=True):
        err = res.states[:, :3] - res.reference.eta_d
        err[:, 2] = res.heading_error
        for i, ax in enumerate(axes):
            ax.plot(res.t, err[:, i], color=col, lw=1.2, label=res.controller)
    for ax, lab in zip(axes, labels, strict=True):
        ax.axhline(0.0, color="black", lw=0.8)
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best")
    axes[-1].set_xlabel("t (s)")
    axes[0].set_title(title or "Tracking error")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def plot_control_input(
    results: Sequence[SimulationResult], path: Path, limits: InputLimits, *,
    colors: Sequence[str] | None = None, title: str | None = None,
) -> None:
    """Held inputs (thrusts) and generalised forces over time (seed Figs. 4 and 7).

    The magnitude limits are drawn as dashed lines.
    """
    cols = _colors(len(results), colors)
    first = results[0]
    n_in = len(first.input_names)
    has_tau = first.tau is not None
    n_rows = max(n_in, 3 if has_tau else 0)
    n_cols = 2 if has_tau else 1
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(6.4 * n_cols * 0.8, 1.7 * n_rows + 1),
                             sharex=True, squeeze=False)
    for res, col in zip(results, cols, strict=True):
        t_edges = res.t
        for i in range(n_in):
            axes[i, 0].stairs(res.commands[:, i], t_edges, color=col, lw=1.1, label=res.controller)
        if has_tau and res.tau is not None:
            for j in range(3):
                axes[j, 1].stairs(res.tau[:, j], t_edges, color=col, lw=1.1, label=res.controller)
    for i, name in enumerate(first.input_names):
        ax = axes[i, 0]
        unit = INPUT_UNITS.get(name[0], "")
        for sgn in (-1, 1):
            ax.axhline(sgn * limits.magnitude[i], color="gray", ls="--", lw=0.9)
        ax.set_ylabel(f"{name} ({unit})" if unit else name)
        ax.grid(True, alpha=0.3)
    if has_tau:
        for j, lab in enumerate(("F_u (N)", "F_v (N)", "F_r (N m)")):
            axes[j, 1].set_ylabel(lab)
            axes[j, 1].grid(True, alpha=0.3)
        for j in range(3, n_rows):
            axes[j, 1].set_visible(False)
        axes[min(2, n_rows - 1), 1].set_xlabel("t (s)")
    axes[n_in - 1, 0].set_xlabel("t (s)")
    axes[0, 0].legend(loc="best", fontsize=8)
    fig.suptitle(title or "Control inputs")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
