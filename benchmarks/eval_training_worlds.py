"""Score policy files on the training worlds of a config: how the shipped snapshot was chosen.

For each policy file, each world of the config gets 32 fixed tasks (12 a in the vessels, the
occluded worlds' own 12-30 a tasks; noise on; ``planner.train.logbook.evaluate``) and the
script prints the success rate and mean turn per step (rad) per world. The evaluation suites
play no part in it.

    .venv/bin/python benchmarks/eval_training_worlds.py --config models/train-config.yaml \\
        runs/potential-snap/*.safetensors
"""

from __future__ import annotations

import argparse

from planner.local.policy_io import load_policy
from planner.train.agent import Agent
from planner.train.config import TrainConfig
from planner.train.logbook import evaluate
from planner.train.rollout import BLOCKED_PREFIX, build_worlds


def _label(name: str) -> str:
    """A world's short name: ``train-r12-f10``, ``blocked train-r12-f10``, ``occluded``."""
    blocked = name.startswith(BLOCKED_PREFIX)
    short = name.removeprefix(BLOCKED_PREFIX).split("/")[-1].removesuffix(".yaml")
    return f"blocked {short}" if blocked else short


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policies", nargs="+", help="policy files, or 'init' for the untrained actor")
    ap.add_argument("--config", default="models/train-config.yaml")
    ap.add_argument("--tasks", type=int, default=32, help="tasks per world")
    args = ap.parse_args()
    cfg = TrainConfig.load(args.config)
    worlds = build_worlds(cfg)
    reach = 0.5 * cfg.network.sensor_width * cfg.sensor_pixel
    for path in args.policies:
        agent = Agent.for_config(cfg)
        if path != "init":
            agent.actor.load_state_dict(load_policy(path).actor.state_dict())
        scores = {}
        for w in worlds:
            if w.name in scores:  # identical occluded worlds: their tasks are the same
                continue
            scores[w.name] = evaluate(agent, [w], cfg, reach, per_world=args.tasks)
        print(path, " | ".join(f"{_label(name)}: "
                               f"{r['success']:.2f} / {r['turn_per_step']:.2f} rad"
                               for name, r in scores.items()))


if __name__ == "__main__":
    main()
