"""PNG analogues of the paper's Figs. 5-9 from one or more run records (matplotlib)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InvalidInput
from .record import Record

FIGURES = (
    "fig5_pose_error",
    "fig6_force_error",
    "fig7_residuals",
    "fig8_manipulability_palm",
    "fig9_stack_status",
)


def _label(record: Record) -> str:
    meta = record.meta
    return f"{meta.get('solver', '?')}" + (
        f" ({meta['backend']})" if meta.get("backend", "-") != "-" else ""
    )


def plot_paper_figures(records: Record | Sequence[Record], out_dir: str | Path) -> list[Path]:
    """Write PNG analogues of Figs. 5-9 for one run, or several overlaid.

    Pose error, force error, residuals, manipulability and palm function, stack status;
    several records (e.g. HQP and projection) are drawn over each other.

    Args:
        records: One record, or several to overlay (same scenario).
        out_dir: Directory for the PNG files (created if needed).

    Returns:
        The paths written, in figure order.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = [records] if isinstance(records, Record) else list(records)
    if not runs:
        raise InvalidInput("plot_paper_figures needs at least one record")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    styles = ["-", "--", ":", "-."]
    n = runs[0]["force"].shape[1]
    paths = []

    def save(fig: Any, name: str) -> None:
        fig.tight_layout()
        path = out / f"{name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    for k, rec in enumerate(runs):
        for i in range(n):
            for j, ax in enumerate(axes):
                ax.semilogy(
                    rec["t"],
                    rec["pose_error"][:, i, j],
                    styles[k % 4],
                    color=f"C{i}",
                    label=f"finger {i + 1}, {_label(rec)}",
                )
    axes[0].set(
        title="Fig. 5: object position error through each finger",
        xlabel="t (s)",
        ylabel="|e_p| (m)",
    )
    axes[1].set(title="Fig. 5: object orientation error", xlabel="t (s)", ylabel="|e_o| (rad)")
    axes[1].legend(fontsize=7)
    save(fig, FIGURES[0])

    fig, ax = plt.subplots(figsize=(7, 3.8))
    for k, rec in enumerate(runs):
        error = np.where(rec["contact_active"], rec["force"] - rec["force_ref"], np.nan)
        for i in range(n):
            ax.plot(
                rec["t"],
                error[:, i],
                styles[k % 4],
                color=f"C{i}",
                label=f"finger {i + 1}, {_label(rec)}",
            )
    ax.set(title="Fig. 6: normal force error", xlabel="t (s)", ylabel="f - f_d (N)")
    ax.legend(fontsize=7)
    save(fig, FIGURES[1])

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    for k, rec in enumerate(runs):
        axes[0].semilogy(rec["t"], rec["eps_f"], styles[k % 4], label=_label(rec))
        axes[1].semilogy(rec["t"], rec["eps_m"], styles[k % 4], label=_label(rec))
    axes[0].set(title="Fig. 7: force residual eps_f", xlabel="t (s)")
    axes[1].set(title="Fig. 7: moment residual eps_m (m^2)", xlabel="t (s)")
    axes[0].legend(fontsize=8)
    save(fig, FIGURES[2])

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    threshold = (
        runs[0].meta.get("parameters", {}).get("limits", {}).get("manipulability_threshold_m2")
    )
    for k, rec in enumerate(runs):
        for i in range(n):
            axes[0].plot(
                rec["t"],
                rec["manipulability"][:, i],
                styles[k % 4],
                color=f"C{i}",
                label=f"finger {i + 1}, {_label(rec)}",
            )
        sigma = np.minimum(rec["palm_sigma"], 0.0)
        for j in range(sigma.shape[1]):
            axes[1].plot(
                rec["t"],
                sigma[:, j],
                styles[k % 4],
                color=f"C{j}",
                label=f"palm {'AB'[j] if j < 2 else j}, {_label(rec)}",
            )
    if threshold is not None:
        axes[0].axhline(threshold, color="k", lw=0.8, label="w_bar")
    axes[0].set(title="Fig. 8: manipulability w_i", xlabel="t (s)", ylabel="w (m^2)")
    axes[1].set(title="Fig. 8: palm function sigma_P = min(F, 0)", xlabel="t (s)")
    axes[0].legend(fontsize=7)
    axes[1].legend(fontsize=7)
    save(fig, FIGURES[3])

    fig, axes = plt.subplots(
        len(runs),
        1,
        figsize=(9, 1.2 + 0.35 * len(runs[0]["task_names"]) * len(runs)),
        squeeze=False,
    )
    for ax, rec in zip(axes[:, 0], runs):
        names = [str(s) for s in rec["task_names"]]
        cmap = matplotlib.colormaps["Greens"].with_extremes(bad="0.85")  # grey: switched off
        ax.imshow(
            np.ma.masked_invalid(rec["task_active"].T),
            aspect="auto",
            cmap=cmap,
            vmin=0,
            vmax=1,
            extent=(rec["t"][0], rec["t"][-1], len(names) - 0.5, -0.5),
            interpolation="nearest",
        )
        ax.set_yticks(range(len(names)), names, fontsize=7)
        ax.set(
            title=f"Fig. 9: stack status, {_label(rec)} (rho or level met; grey: off)",
            xlabel="t (s)",
        )
    save(fig, FIGURES[4])
    return paths
