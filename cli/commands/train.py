"""`microbot train`: DDPG + HER + curriculum, checkpointed and resumable."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Optional

import typer

from microbot.common import JSON_HELP, check_writable_dir, command, emit, err, fail, out


@command
def train(
    config: Optional[Path] = typer.Option(
        None, "--config", help="YAML of training options (any field of TrainConfig; see "
        "planner/train/config.py). Default: the SI's hyperparameters."),
    steps: Optional[int] = typer.Option(None, "--steps", help="Gradient updates to run in "
                                        "total (overrides total_updates)."),
    time_budget: Optional[float] = typer.Option(
        None, "--time-budget", help="Stop after this many seconds of wall time (a final "
        "checkpoint is written)."),
    resume: Optional[Path] = typer.Option(
        None, "--resume", help="Checkpoint file or run folder to continue: networks, "
        "optimisers, counters, curriculum, RNG streams and the replay memory."),
    out_dir: Optional[Path] = typer.Option(
        None, "--out", help="Run folder: checkpoint.pt, replay.npz, policy.safetensors, log.csv, "
        "learning_curve.png (default runs/train); with --export, the folder the policy file "
        "and its card go to (required)."),
    device: Optional[str] = typer.Option(None, "--device", help="cpu or cuda."),
    seed: Optional[int] = typer.Option(None, "--seed", help="Seed of the whole run."),
    export: Optional[Path] = typer.Option(
        None, "--export", help="Instead of training: write the run's snapshot SNAPSHOT (a "
        "snapshots/policy-UPDATES.safetensors, policy.safetensors or checkpoint.pt of a run "
        "folder) into --out as policy.safetensors with its MODEL_CARD.md: the stages, the run's "
        "config and a training-world evaluation."),
    evaluation: Optional[list[str]] = typer.Option(
        None, "--evaluation", help="With --export: LABEL=FILE, the saved output of `microbot "
        "evaluate --json` (or its summary.json) to tabulate in the card under LABEL; "
        "repeatable, side by side in the order given."),
    notes: Optional[Path] = typer.Option(
        None, "--notes", help="With --export: a Markdown file appended to the card as it is."),
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
):
    """Train the local policy: DDPG with hindsight experience replay and a distance curriculum.

    Robots in the SI's training vessels (cylinders of height 100 a) and free space reach goals
    at most D(k) = S_m (T_e + (T_s - T_e) exp(-k/T_d)) away. Ctrl-C or SIGTERM writes a final
    checkpoint; --resume picks the run up where it stopped. Progress goes to stderr.
    """
    if export is not None:
        _export(export, out_dir, evaluation or [], notes, as_json)
        return
    if evaluation or notes is not None:
        fail("--evaluation and --notes are for --export")
    out_dir = out_dir if out_dir is not None else Path("runs/train")
    from planner.train.config import TrainConfig
    from planner.train.ddpg import Trainer

    cfg = TrainConfig.load(config) if config is not None else TrainConfig()
    if steps is not None:
        if steps <= 0:
            fail(f"--steps: must be > 0 (got {steps})")
        cfg.total_updates = steps
    if time_budget is not None:
        if time_budget <= 0:
            fail(f"--time-budget: must be > 0 seconds (got {time_budget})")
        cfg.time_budget = time_budget
    if device is not None:
        cfg.device = device
    if seed is not None:
        cfg.seed = seed
    cfg.validate("options")
    check_writable_dir(out_dir)
    if resume is not None and not Path(resume).exists():
        fail(f"--resume {resume}: no such checkpoint")
    curve = _LearningCurve()
    trainer = Trainer(cfg, out_dir, resume=resume, after_save=curve)
    with _progress(disable=as_json or not err.is_terminal) as bar:
        task = bar.add_task("training", total=cfg.total_updates, completed=trainer.updates,
                            info="")
        result = trainer.run(
            progress=lambda updates, info: bar.update(task, completed=updates, info=info))
    curve(out_dir, final=True)
    if (out_dir / "learning_curve.png").exists():
        result["outputs"]["learning_curve"] = str(out_dir / "learning_curve.png")
    emit(result, as_json, _render)


def _export(snapshot: Path, out_dir: Optional[Path], evaluation: list[str],
            notes: Optional[Path], as_json: bool) -> None:
    """`train --export`: the policy file and its card, written together once both are ready."""
    from planner.io.model_card import model_card, read_evaluation
    from planner.io.policy_export import export_policy
    from planner.train.checkpoint import OUTPUTS
    from planner.util.atomic import atomic_path

    if out_dir is None:
        fail("--export: give --out DIR, the folder for policy.safetensors and MODEL_CARD.md")
    if not snapshot.is_file():
        fail(f"--export {snapshot}: no such snapshot file")
    tables = {}
    for item in evaluation:
        label, sep, file = item.partition("=")
        if not sep or not label or not file:
            fail(f"--evaluation {item}: expected LABEL=FILE")
        try:
            tables[label] = read_evaluation(Path(file))
        except ValueError as exc:
            fail(f"--evaluation {exc}")
    text = ""
    if notes is not None:
        try:
            text = notes.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            fail(f"--notes {notes}: cannot read ({exc.__class__.__name__})")
    check_writable_dir(out_dir)
    facts = export_policy(snapshot)
    facts["name"] = OUTPUTS["policy"]
    card_text = model_card(facts, tables, text)
    out_dir.mkdir(parents=True, exist_ok=True)
    policy, card = out_dir / OUTPUTS["policy"], out_dir / "MODEL_CARD.md"
    with atomic_path(policy) as tmp_policy, atomic_path(card) as tmp_card:
        Path(tmp_policy).write_bytes(facts["data"])
        Path(tmp_card).write_text(card_text)
    result = {"policy": str(policy), "model_card": str(card), "sha256": facts["sha256"],
              "training_worlds": facts["training_worlds"]}
    if as_json:
        emit(result, True, None)
        return
    out.print(f"wrote {policy} and {card}", markup=False, soft_wrap=True)
    for row in facts["training_worlds"]:
        out.print(f"  {row['world']:32s} {row['success']:5.0%}  {row['steps_per_task']:.1f} "
                  f"steps per task  {row['turn_per_step']:.2f} rad per step  "
                  f"{row['collisions_per_step']:.2f} collisions per step", markup=False)


class _LearningCurve:
    """Draws learning_curve.png from log.csv: after a checkpoint at most once a minute (a
    picture costs more than the checkpoint of a small run), and at the end of the run."""

    def __init__(self, every_seconds: float = 60.0):
        self.every = every_seconds
        self.last = time.monotonic()

    def __call__(self, run_dir: Path, final: bool = False) -> None:
        if not final and time.monotonic() - self.last < self.every:
            return
        from planner.io.plots import plot_learning_curve

        self.last = time.monotonic()
        log = Path(run_dir) / "log.csv"
        if not log.exists():
            return
        try:
            plot_learning_curve(log, Path(run_dir) / "learning_curve.png")
        except Exception:  # a picture must never cost a checkpoint or a long run
            pass


def _progress(disable: bool):
    """The training bar: updates done, timing, and the last log row's summary (literal)."""
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                               TimeElapsedColumn, TimeRemainingColumn)

    return Progress(
        TextColumn("{task.description}", style="bold", markup=False), BarColumn(), MofNCompleteColumn(),
        TimeElapsedColumn(), TimeRemainingColumn(),
        TextColumn("{task.fields[info]}", markup=False),
        console=err, transient=False, disable=disable,
    )


def _render(r: dict) -> None:
    state = "interrupted" if r["interrupted"] else "finished"
    out.print(f"{state} after {r['updates']} updates, {r['episodes']} episodes, "
              f"{r['wall_seconds']:.0f} s; recent success rate {r['success_rate']:.2f}")
    for name, path in r["outputs"].items():
        out.print(f"  {name:15s} {path}", markup=False, soft_wrap=True)
