"""PNG analogues of the paper's Figs. 5-9 from one or more run records (matplotlib).

Every axis names its quantity and unit; every encoding has a legend or a colour bar (colour:
the finger; line style: the run, when several are overlaid; Fig. 9: a colour bar). A panel
with nothing to show for the runs given (no force error on the ideal plant, whose sensed
forces are the desired ones; a palm function that never goes below zero) says so in the
panel instead of drawing a flat line.

Fingers are named by the record's ``meta``: the contact axis (Figs. 5, 6) by
``meta["contacts"]`` (else the scenario's ``[[contacts]]``), the fingertip axis (Fig. 8) by
``meta["fingertips"]``; a suffix all names share (``_anchor`` on Alex) is left out. Records
without the names say ``finger 1``, ``finger 2``, ... The planar exchange has 4 contacts of
4 fingertips; the 3-D hold on Alex 6 contacts of 10 fingertips.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InvalidInput
from .record import Record
from .summary import IDEAL_PLANTS

FIGURES = (
    "fig5_pose_error",
    "fig6_force_error",
    "fig7_residuals",
    "fig8_manipulability_palm",
    "fig9_stack_status",
)
"""File names (without ``.png``) of the figures, in order."""

_STYLES = ("-", "--", ":", "-.")
_TIME_LABEL = "time t (s)"
_OFF_GREY = "0.75"


def _label(record: Record, runs: Sequence[Record] = ()) -> str:
    """``solver (backend)``, plus ``on <plant>`` when ``runs`` mix plants."""
    meta = record.meta
    label = f"{meta.get('solver', '?')}" + (
        f" ({meta['backend']})" if meta.get("backend", "-") != "-" else ""
    )
    if len({r.meta.get("plant") for r in runs}) > 1:
        label += f" on {meta.get('plant', '?')}"
    return label


def paper_figures(records: Record | Sequence[Record]) -> dict[str, Any]:
    """Figs. 5-9 as matplotlib figures (not saved, no pyplot state), keyed by :data:`FIGURES`.

    Args:
        records: One record, or several to overlay (same scenario; e.g. HQP and projection).

    Returns:
        ``{name: matplotlib.figure.Figure}`` in figure order.

    Raises:
        InvalidInput: if no record is given.
    """
    runs = [records] if isinstance(records, Record) else list(records)
    if not runs:
        raise InvalidInput("plot_paper_figures needs at least one record")
    return {
        FIGURES[0]: _fig5_pose_error(runs),
        FIGURES[1]: _fig6_force_error(runs),
        FIGURES[2]: _fig7_residuals(runs),
        FIGURES[3]: _fig8_manipulability_palm(runs),
        FIGURES[4]: _fig9_stack_status(runs),
    }


def plot_paper_figures(records: Record | Sequence[Record], out_dir: str | Path) -> list[Path]:
    """Write PNG analogues of Figs. 5-9 for one run, or several overlaid.

    Pose error, force error, residuals, manipulability and palm function, stack status;
    several records (e.g. HQP and projection) are drawn over each other (see
    :func:`paper_figures` for the figures themselves).

    Args:
        records: One record, or several to overlay (same scenario).
        out_dir: Directory for the PNG files (created if needed).

    Returns:
        The paths written, in figure order.
    """
    figures = paper_figures(records)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, fig in figures.items():
        path = out / f"{name}.png"
        fig.savefig(path, dpi=110)
        paths.append(path)
    return paths


# ----------------------------------------------------------------------------- helpers


def _names(record: Record, key: str, n: int) -> list[str]:
    """The ``n`` names of ``meta[key]`` (``"contacts"``, ``"fingertips"``), shortened.

    Falls back to the scenario's ``[[contacts]]`` tips for the contacts, then to
    ``finger 1`` ... ``finger n``. A suffix every name shares (from its last ``_``, e.g.
    ``_anchor``) is dropped.
    """
    names = record.meta.get(key)
    if key == "contacts" and not isinstance(names, list):
        contacts = record.meta.get("parameters", {}).get("contacts")
        if isinstance(contacts, list) and all(isinstance(c, dict) for c in contacts):
            names = [c.get("tip") for c in contacts]
    if not (isinstance(names, list) and len(names) == n and all(isinstance(x, str) for x in names)):
        return [f"finger {i + 1}" for i in range(n)]
    suffix = "_" + names[0].rsplit("_", 1)[-1] if "_" in names[0] else ""
    if n > 1 and suffix and all(x.endswith(suffix) and x != suffix for x in names):
        return [x[: -len(suffix)] for x in names]
    return list(names)


def _contact_names(rec: Record, i: int) -> str:
    return _names(rec, "contacts", rec["contact_active"].shape[1])[i]


def _contact_colour(rec: Record, i: int) -> int:
    """The colour index of contact ``i``: its fingertip's (the same finger, one colour)."""
    tips, contacts = rec.meta.get("fingertips"), rec.meta.get("contacts")
    if isinstance(tips, list) and isinstance(contacts, list) and i < len(contacts):
        if contacts[i] in tips:
            return tips.index(contacts[i])
    return i


def _tip_names(rec: Record, i: int) -> str:
    return _names(rec, "fingertips", rec["manipulability"].shape[1])[i]


def _figure(
    runs: Sequence[Record], nrows: int, ncols: int, width: float, height: float
) -> tuple[Any, list[Any]]:
    """A figure (no pyplot) titled with the runs it shows, and its axes in reading order."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="tight")
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    scenarios = sorted(
        {
            str(r.meta.get("scenario") or "run")
            + (f" ({r.meta['robot']})" if isinstance(r.meta.get("robot"), str) else "")
            for r in runs
        }
    )
    shown = ", ".join(f"{_label(r)} on the {r.meta.get('plant', '?')} plant" for r in runs)
    fig.suptitle(f"{', '.join(scenarios)}: {shown}", fontsize=9)
    return fig, list(axes)


def _nothing_to_show(ax: Any, runs: Sequence[Record], why: str) -> None:
    """A centred note instead of a flat line; the time axis still spans the runs."""
    ax.text(0.5, 0.5, why, ha="center", va="center", transform=ax.transAxes, wrap=True)
    ax.set_yticks([])
    t0 = min(float(r["t"][0]) for r in runs)
    t1 = max(float(r["t"][-1]) for r in runs)
    if t1 > t0:
        ax.set_xlim(t0, t1)


def _has_values(values: np.ndarray, positive: bool = False) -> bool:
    """Whether ``values`` has a finite entry that is non-zero (``positive``: > 0, for logs)."""
    finite = values[np.isfinite(values)]
    return bool((finite > 0).any() if positive else (finite != 0).any())


def _per_finger(
    ax: Any,
    runs: Sequence[Record],
    values_of: Callable[[Record], np.ndarray | None],
    log: bool = False,
    name: str = "finger",
    names: Callable[[Record, int], str] | None = None,
    colours: Callable[[Record, int], int] | None = None,
) -> int:
    """Plot column ``i`` of ``values_of(run)`` in colour ``Ci``, one line style per run.

    ``names`` and ``colours`` give column ``i``'s label and colour index instead.

    Runs whose values are None or have nothing to show are left out. Returns the number of
    lines drawn (a legend is added when there is any: beside the axes past 6 lines).
    """
    drawn = 0
    for k, rec in enumerate(runs):
        values = values_of(rec)
        if values is None or not _has_values(values, positive=log):
            continue
        if log:
            values = np.where(values > 0, values, np.nan)
        for i in range(values.shape[1]):
            label = names(rec, i) if names is not None else f"{name} {i + 1}"
            if len(runs) > 1:
                label += f", {_label(rec, runs)}"
            plot = ax.semilogy if log else ax.plot
            colour = colours(rec, i) if colours is not None else i
            plot(rec["t"], values[:, i], _STYLES[k % 4], color=f"C{colour % 10}", label=label)
            drawn += 1
    if drawn:
        _legend(ax, drawn)
    return drawn


def _legend(ax: Any, entries: int) -> None:
    """A legend in the axes, or beside them (right) when it has more than 6 entries."""
    if entries > 6:
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    else:
        ax.legend(fontsize=7, ncols=2 if entries > 4 else 1)


# ----------------------------------------------------------------------------- figures


def _fig5_pose_error(runs: Sequence[Record]) -> Any:
    fig, axes = _figure(runs, 1, 2, 11, 4.0)
    quantities = ("object position error |e_p| (m)", "object orientation error |e_o| (rad)")
    for j, (ax, quantity) in enumerate(zip(axes, quantities)):

        def component(rec: Record, j: int = j) -> np.ndarray:
            return np.asarray(rec["pose_error"][:, :, j], dtype=float)

        if not _per_finger(
            ax, runs, component, log=True, names=_contact_names, colours=_contact_colour
        ):
            _nothing_to_show(ax, runs, "no contact was active,\nor the error was zero throughout")
        ax.set(xlabel=_TIME_LABEL, ylabel=quantity)
    axes[0].set_title("Fig. 5: object position error through each finger")
    axes[1].set_title("Fig. 5: object orientation error through each finger")
    return fig


def _fig6_force_error(runs: Sequence[Record]) -> Any:
    fig, (ax,) = _figure(runs, 1, 1, 7, 4.0)

    def error(rec: Record) -> np.ndarray | None:
        if rec.meta.get("plant") in IDEAL_PLANTS:
            return None
        return np.where(rec["contact_active"], rec["force"] - rec["force_ref"], np.nan)

    if not _per_finger(ax, runs, error, names=_contact_names, colours=_contact_colour):
        ideal = all(r.meta.get("plant") in IDEAL_PLANTS for r in runs)
        _nothing_to_show(
            ax,
            runs,
            "ideal plant: the sensed forces are the desired ones\n(no force error to show)"
            if ideal
            else "no force error: no contact was active, or the error was zero",
        )
    ax.set(
        title="Fig. 6: normal force error at each active contact",
        xlabel=_TIME_LABEL,
        ylabel="force error f - f_d (N)",
    )
    return fig


def _fig7_residuals(runs: Sequence[Record]) -> Any:
    fig, axes = _figure(runs, 1, 2, 11, 4.0)
    panels = (
        ("eps_f", "force residual eps_f (dimensionless)"),
        ("eps_m", "moment residual eps_m (m^2)"),
    )
    for ax, (key, quantity) in zip(axes, panels):
        drawn = 0
        for k, rec in enumerate(runs):
            values = np.asarray(rec[key], dtype=float)
            if not _has_values(values, positive=True):
                continue
            values = np.where(values > 0, values, np.nan)
            ax.semilogy(rec["t"], values, _STYLES[k % 4], color="C0", label=_label(rec, runs))
            drawn += 1
        if drawn:
            ax.legend(fontsize=8)
        elif not any(np.isfinite(np.asarray(rec[key], dtype=float)).any() for rec in runs):
            # NaN: no active contact on any tick (the residual of no contact is undefined)
            _nothing_to_show(ax, runs, f"{key} undefined throughout: no active contact")
        else:
            _nothing_to_show(ax, runs, f"{key} = 0 throughout")
        ax.set(xlabel=_TIME_LABEL, ylabel=quantity)
    axes[0].set_title("Fig. 7: eps_f = |sum_i n_i|^2 / 2 (eq. 22)")
    axes[1].set_title("Fig. 7: eps_m = |sum_i c_i x n_i|^2 / 2 (eq. 23)")
    return fig


def _palm_names(rec: Record, j: int) -> str:
    palms = [str(n) for n in rec["task_names"] if str(n).startswith("palm")]
    return palms[j] if j < len(palms) and len(palms) == rec["palm_sigma"].shape[1] else f"palm {j}"


def _fig8_manipulability_palm(runs: Sequence[Record]) -> Any:
    fig, axes = _figure(runs, 1, 2, 11, 4.0)
    threshold = (
        runs[0].meta.get("parameters", {}).get("limits", {}).get("manipulability_threshold_m2")
    )
    drawn = _per_finger(
        axes[0], runs, lambda rec: np.asarray(rec["manipulability"]), names=_tip_names
    )
    if threshold is not None:
        axes[0].axhline(threshold, color="k", lw=0.8, label="threshold w_bar")
        _legend(axes[0], drawn + 1)
    if not drawn:
        _nothing_to_show(axes[0], runs, "manipulability 0 throughout")
    axes[0].set(
        title="Fig. 8: manipulability of each finger",
        xlabel=_TIME_LABEL,
        ylabel=f"manipulability w_i (m^{_position_rows(runs[0])})",
    )

    def sigma(rec: Record) -> np.ndarray | None:
        values = np.asarray(rec["palm_sigma"], dtype=float)
        return np.minimum(values, 0.0) if values.ndim == 2 and values.shape[1] else None

    if not _per_finger(axes[1], runs, sigma, names=_palm_names):
        has_palms = any(sigma(r) is not None for r in runs)
        _nothing_to_show(
            axes[1],
            runs,
            "sigma_P = 0 throughout: F >= 0, no palm entered\nthe surface S around the object"
            if has_palms
            else "no palm-distance task in the stack",
        )
    axes[1].set(
        title="Fig. 8: palm function sigma_P = min(F, 0) (eq. 26)",
        xlabel=_TIME_LABEL,
        ylabel="sigma_P (dimensionless, < 0 inside S)",
    )
    return fig


def _position_rows(record: Record) -> int:
    """How many position rows the manipulability has (its unit is m^rows): 2 planar, 3 in 3-D.

    From ``meta["twist_rows"]``; records without it are planar (2).
    """
    rows = record.meta.get("twist_rows")
    if isinstance(rows, list) and rows:
        return sum(1 for r in rows if isinstance(r, int) and 0 <= r < 3)
    return 2


def _fig9_stack_status(runs: Sequence[Record]) -> Any:
    import matplotlib
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    n_tasks = len(runs[0]["task_names"])
    fig, axes = _figure(runs, len(runs), 1, 10, 1.6 + 0.35 * n_tasks * len(runs))
    greens = matplotlib.colormaps["Greens"]
    for ax, rec in zip(axes, runs):
        names = [str(s) for s in rec["task_names"]]
        activity = np.ma.masked_invalid(np.asarray(rec["task_active"], dtype=float).T)
        projection = rec.meta.get("solver") == "projection"
        # rho of the projection law is continuous; a hierarchy level is met or not: two greens
        cmap = greens if projection else ListedColormap([greens(0.2), greens(0.85)])
        cmap = cmap.with_extremes(bad=_OFF_GREY)
        image = ax.imshow(
            activity,
            aspect="auto",
            cmap=cmap,
            vmin=0,
            vmax=1,
            extent=(rec["t"][0], rec["t"][-1], len(names) - 0.5, -0.5),
            interpolation="nearest",
        )
        bar = fig.colorbar(image, ax=ax, pad=0.01)
        if projection:
            bar.set_label("task activation rho (dimensionless)", fontsize=8)
        else:
            bar.set_ticks([0.25, 0.75], labels=["0: not met", "1: met"], fontsize=8)
            bar.set_label("task's level met at the tick", fontsize=8)
        if np.ma.is_masked(activity):
            ax.legend(
                handles=[Patch(color=_OFF_GREY, label="task switched off")],
                fontsize=7,
                loc="lower right",
                bbox_to_anchor=(1.0, 1.0),
                frameon=False,
            )
        ax.set_yticks(range(len(names)), names, fontsize=7)
        ax.set(
            title=f"Fig. 9: stack status, {_label(rec, runs)}",
            xlabel=_TIME_LABEL,
            ylabel="task (priority order)",
        )
    return fig
