"""Pictures: learning curves and the like (matplotlib, no display needed)."""

from __future__ import annotations

import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from planner.util.atomic import atomic_path  # noqa: E402


def save_figure(fig, path: str | Path, dpi: int = 130, tight: bool = True) -> None:
    """Save a figure atomically (PNG unless the suffix says otherwise) and close it.

    ``tight=False`` keeps the figure's own size, for layouts placed by hand.
    """
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight" if tight else None,
                    format=path.suffix.lstrip(".") or "png")
    plt.close(fig)


def plot_learning_curve(log_csv: str | Path, out_png: str | Path) -> None:
    """Success rate, curriculum distance and critic loss against updates, from the CSV log."""
    with open(log_csv) as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return
    col = lambda k: [float(r[k]) for r in rows]  # noqa: E731
    updates = col("updates")
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    ax1.plot(updates, col("success_rate"), color="tab:green",
             label="training episodes (noisy actions, last 200)")
    if rows and "eval_success" in rows[0]:
        ev = [(u, float(r["eval_success"])) for u, r in zip(updates, rows)
              if r.get("eval_success") not in (None, "", "nan")]
        if ev:
            ax1.plot(*zip(*ev), "o-", color="tab:purple", ms=4,
                     label="deterministic actor, fixed 12 a tasks")
    ax1.set_xlabel("updates")
    ax1.set_ylabel("success rate")
    ax1.set_ylim(-0.02, 1.02)
    ax1.grid(alpha=0.3)
    twin = ax1.twinx()
    twin.plot(updates, col("curriculum_distance"), color="tab:gray", ls="--",
              label="curriculum D(k), a")
    twin.set_ylabel("curriculum distance D(k), a")
    lines = ax1.get_lines() + twin.get_lines()
    ax1.legend(lines, [ln.get_label() for ln in lines], loc="lower right")
    ax1.set_title("Episodes reaching their goal")
    ax2.plot(updates, col("critic_loss"), color="tab:red", label="critic (Q) loss")
    ax2.set_yscale("log")
    ax2.set_xlabel("updates")
    ax2.set_ylabel("mean squared TD error")
    ax2.grid(alpha=0.3)
    ax2b = ax2.twinx()
    ax2b.plot(updates, col("q_mean"), color="tab:blue", label="mean Q")
    ax2b.set_ylabel("mean Q(s, a)")
    lines = ax2.get_lines() + ax2b.get_lines()
    ax2.legend(lines, [ln.get_label() for ln in lines], loc="upper right")
    ax2.set_title("Critic")
    fig.tight_layout()
    save_figure(fig, out_png)
