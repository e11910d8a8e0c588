"""Score policy files on the training worlds of a config: how the shipped snapshot was chosen.

For each policy file, each world of the config gets 32 fixed tasks (12 a in the vessels, the
occluded worlds' own 12-30 a tasks; noise on; ``planner.train.logbook.evaluate``) and the
script prints per world the success rate, mean steps per task, mean turn per step (rad) and
collisions per step. The evaluation suites play no part in it.

    .venv/bin/python benchmarks/eval_training_worlds.py --config models/train-config.yaml \\
        runs/staged/snapshots/*.safetensors
"""

from __future__ import annotations

import argparse

from planner.io.policy_export import training_world_table
from planner.local.policy_io import load_policy
from planner.train.config import TrainConfig
from planner.train.rollout import BLOCKED_PREFIX


def _label(name: str) -> str:
    """A world's short name: ``train-r12-f10``, ``blocked train-r12-f10``, ``occluded``."""
    blocked = name.startswith(BLOCKED_PREFIX)
    short = name.removeprefix(BLOCKED_PREFIX).split("/")[-1].removesuffix(".yaml")
    return f"blocked {short}" if blocked else short


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policies", nargs="+", help="policy files")
    ap.add_argument("--config", default="models/train-config.yaml")
    ap.add_argument("--tasks", type=int, default=32, help="tasks per world")
    args = ap.parse_args()
    cfg = TrainConfig.load(args.config)
    for path in args.policies:
        rows = training_world_table(load_policy(path), cfg, args.tasks)
        print(path, " | ".join(f"{_label(r['world'])}: {r['success']:.2f} / "
                               f"{r['steps_per_task']:.2f} steps / "
                               f"{r['turn_per_step']:.2f} rad / {r['collisions_per_step']:.2f}"
                               for r in rows), flush=True)


if __name__ == "__main__":
    main()
