"""Pictures and tables of the studies (:mod:`planner.evaluation.studies`): Fig. 6 and the
SI's Figs. S4/S5. Axes in a and τ."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from planner.hierarchy import SUCCESS_RADIUS
from planner.io.plots import plt, save_figure

CONTROLLER_COLOURS = {"policy": "tab:blue", "greedy": "tab:orange"}
TARGET_COLOURS = plt.cm.tab10(np.arange(8))


def _write_rows(path: Path, rows: list[dict], columns: list[str]) -> None:
    """``columns`` (the documented ones, in order) that the rows carry, then any other key of
    theirs: nothing a row records is dropped; a non-finite number is an empty cell."""
    from planner.util.table_columns import columns_of

    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=columns_of(rows, columns))
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if isinstance(v, float) and not math.isfinite(v) else v)
                        for k, v in r.items()})


def write_fig6_csv(path: Path, result: dict) -> None:
    from planner.evaluation.studies import FIG6_COLUMNS

    _write_rows(path, result["rows"], FIG6_COLUMNS)


def write_free_csvs(rows_path: Path, tracks_path: Path, result: dict) -> None:
    """One row per run, and every run's track (one row per control step)."""
    from planner.evaluation.studies import FREE_COLUMNS, FREE_TRACK_COLUMNS

    _write_rows(rows_path, result["rows"], FREE_COLUMNS)
    with open(tracks_path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(FREE_TRACK_COLUMNS)
        for tr in result["tracks"]:
            for k, (p, t, d) in enumerate(zip(tr["positions"], tr["t"], tr["distance"])):
                w.writerow([tr["setting"], tr["controller"], tr["kind"], tr["run"], k,
                            repr(float(t)), *(repr(float(v)) for v in p), repr(float(d))])


def plot_fig6(result: dict, path, title: str = "") -> None:
    """Arrival time against shortest-path distance, one colour per controller, with each
    controller's fitted line and the v_sp lower bound."""
    rows = result["rows"]
    fig, ax = plt.subplots(figsize=(11, 7.5))
    x_max = max([r["path_length"] for r in rows] + [1.0]) * 1.05
    budget_time = result["max_steps"] * result["control_dt"]
    for fit in result["fits"]:
        name = fit["controller"]
        colour = CONTROLLER_COLOURS.get(name, "tab:green")
        ok = [r for r in rows if r["controller"] == name and r["reached"]]
        miss = [r for r in rows if r["controller"] == name and not r["reached"]]
        ax.scatter([r["path_length"] for r in ok], [r["time"] for r in ok], s=36,
                   color=colour, alpha=0.8, edgecolor="black", linewidth=0.4,
                   label=f"{name}: reached ({len(ok)} of {len(ok) + len(miss)})")
        if miss:
            ax.scatter([r["path_length"] for r in miss], [budget_time] * len(miss), s=60,
                       marker="x", color=colour, label=f"{name}: not reached in "
                       f"{result['max_steps']} steps (drawn at the budget)")
        if fit["n"] >= 2 and math.isfinite(fit["slope"]):
            xs = np.array([0.0, x_max])
            sign = "+" if fit["intercept"] >= 0 else "−"
            ax.plot(xs, fit["slope"] * xs + fit["intercept"], color=colour, lw=2,
                    label=f"{name} fit: t = {fit['slope']:.4f} τ/a × d {sign} "
                          f"{abs(fit['intercept']):.3f} τ (R² {fit['r2']:.2f}; "
                          f"{fit['speed']:.0f} a/τ)")
        med = fit.get("median_time_ratio", math.nan)
        if math.isfinite(med) and math.isfinite(result["lower_bound_slope"]):
            xs = np.array([0.0, x_max])
            ax.plot(xs, med * result["lower_bound_slope"] * xs, color=colour, lw=1.5, ls=":",
                    label=f"{name} median: t = {med:.2f} × d / v_sp")
    lb = result["lower_bound_slope"]
    if math.isfinite(lb):
        xs = np.array([0.0, x_max])
        ax.plot(xs, lb * xs, color="black", ls="--", lw=1.5,
                label=f"lower bound t = d / v_sp ({lb:.4f} τ/a)")
    ax.set_xlim(0, x_max)
    ax.set_ylim(bottom=0)
    ax.set_xlabel("shortest-path distance d (a)", fontsize=13)
    ax.set_ylabel("arrival time t (τ)", fontsize=13)
    ax.tick_params(labelsize=12)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=10.5, loc="upper left")
    ax.set_title(title or f"Arrival time against shortest-path distance: {len(rows)} runs, "
                 f"{result['cells']} cells", fontsize=13)
    save_figure(fig, path, dpi=130)


def _box3d(ax, lo, hi) -> None:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect((1, 1, 1))


def plot_free_grid(result: dict, controller: str, path, title: str = "") -> None:
    """The SI's 3 × 3 figure for one controller: columns the settings; rows (1) trajectories
    to the eight targets, (2) trajectories around (-30, -30, -30), (3) their distance to it
    against time."""
    from matplotlib.ticker import MaxNLocator

    from planner.evaluation.studies import LOCALISE_TARGET

    settings = [s["label"] for s in result["settings"]]
    tracks = [t for t in result["tracks"] if t["controller"] == controller]
    fig = plt.figure(figsize=(13.5, 13))
    letters = "ABCDEFGHI"
    tgt = np.asarray(LOCALISE_TARGET)
    zoom = 6.0
    for c, label in enumerate(settings):
        mine = [t for t in tracks if t["setting"] == label]
        info = result["settings"][c]
        # Row 1: the eight targets.
        ax = fig.add_subplot(3, 3, 1 + c, projection="3d")
        for tr in (t for t in mine if t["kind"] == "targets"):
            p = tr["positions"]
            col = TARGET_COLOURS[tr["run"] % 8]
            ax.plot(p[:, 0], p[:, 1], p[:, 2], color=col, lw=1.1)
            ax.scatter(*tr["target"], color=col, marker="*", s=90, edgecolor="black",
                       linewidth=0.4, depthshade=False)
        ax.scatter(0, 0, 0, color="black", s=30, depthshade=False)
        if info["flow"] is not None:
            u = np.asarray(info["flow"])
            u = 25 * u / np.linalg.norm(u)
            ax.quiver(0, 0, 0, *u, color="tab:cyan", lw=3, arrow_length_ratio=0.3)
            ax.text(*(1.2 * u), "flow u", color="darkcyan", fontsize=11, fontweight="bold")
        _box3d(ax, (-40, -40, -40), (40, 40, 40))
        ax.set_title(f"({letters[c]}) {label}: to the 8 targets", fontsize=12)
        # Row 2: the runs to (-30, -30, -30), near it.
        ax2 = fig.add_subplot(3, 3, 4 + c, projection="3d")
        local = [t for t in mine if t["kind"] == "localise"]
        shade = (lambda j: plt.cm.viridis(0.9 * j / max(1, len(local) - 1)))  # noqa: E731
        for j, tr in enumerate(local):
            p = tr["positions"]
            near = np.all(np.abs(p - tgt) <= zoom, axis=1)
            q = np.where(near[:, None], p, np.nan)  # gaps where the track leaves the box
            ax2.plot(q[:, 0], q[:, 1], q[:, 2], lw=1.0, color=shade(j))
        ax2.scatter(*tgt, color="tab:red", marker="*", s=160, edgecolor="black",
                    linewidth=0.5, depthshade=False)
        _box3d(ax2, tgt - zoom, tgt + zoom)
        ax2.set_title(f"({letters[3 + c]}) within {zoom:g} a of (−30, −30, −30)", fontsize=12)
        # Row 3: distance to (-30, -30, -30) against time.
        ax3 = fig.add_subplot(3, 3, 7 + c)
        for j, tr in enumerate(local):
            ax3.plot(tr["t"], tr["distance"], lw=1.2, color=shade(j),
                     label=f"run {tr['run']}")
        ax3.axhline(SUCCESS_RADIUS, color="tab:red", ls="--", lw=1,
                    label=f"success radius {SUCCESS_RADIUS:g} a")
        ax3.set_xlabel("time (τ)", fontsize=12)
        ax3.set_ylabel("distance to (−30, −30, −30) (a)", fontsize=11)
        ax3.set_ylim(bottom=0)
        ax3.set_xlim(left=0)
        ax3.grid(alpha=0.3)
        ax3.set_title(f"({letters[6 + c]}) {label}", fontsize=12)
        if c == 0:
            ax3.legend(fontsize=9)
        for a3, ticks in ((ax, 5), (ax2, 3)):
            a3.set_xlabel("x (a)", labelpad=2)
            a3.set_ylabel("y (a)", labelpad=2)
            a3.set_zlabel("z (a)", labelpad=6)
            a3.tick_params(labelsize=9, pad=0)
            for axis in (a3.xaxis, a3.yaxis, a3.zaxis):
                axis.set_major_locator(MaxNLocator(ticks))
            a3.view_init(elev=22, azim=-60)
    study = result["study"].upper()
    fig.suptitle(title or f"Fig. {study} ({controller} controller): navigation and "
                 f"localization in free space, {result['max_steps']} control steps "
                 f"({result['max_steps'] * result['control_dt']:g} τ)", fontsize=14, y=0.995)
    fig.tight_layout(rect=(0, 0, 1, 0.98))
    save_figure(fig, path, dpi=130)
