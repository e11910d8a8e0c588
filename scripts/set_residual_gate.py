"""Copy a residual policy file with another residual gate and, optionally, another local
detour (the weights and every other field unchanged), then load the copy to check it.

The shipped policy is run C's snapshot, trained under the ``ahead`` gate and shipped with the
``clear`` one and the sensor's local detour (models/MODEL_CARD.md)::

    .venv/bin/python scripts/set_residual_gate.py runs/mine/policy.safetensors \\
        my-policy.safetensors clear --detour sensor
"""

from __future__ import annotations

import argparse
import sys

from safetensors import safe_open
from safetensors.torch import save_file

from planner.errors import MicrobotError
from planner.local.policy_io import LOCAL_DETOURS, load_policy
from planner.local.residual import RESIDUAL_GATES, ResidualActor


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("source", help="a residual policy file (.safetensors)")
    ap.add_argument("out", help="the copy to write")
    ap.add_argument("gate", choices=RESIDUAL_GATES)
    ap.add_argument("--detour", choices=LOCAL_DETOURS, default=None,
                    help="the local detour (default: the source's)")
    args = ap.parse_args()
    try:
        if not isinstance(load_policy(args.source).actor, ResidualActor):
            raise MicrobotError(f"{args.source}: not a residual policy (it has no gate)")
        with safe_open(args.source, "pt") as f:
            meta = dict(f.metadata())
            tensors = {k: f.get_tensor(k) for k in f.keys()}
        meta["residual_gate"] = args.gate
        if args.detour == "none":
            meta.pop("local_detour", None)
        elif args.detour is not None:
            meta["local_detour"] = args.detour
        save_file(tensors, args.out, metadata=meta)
        load_policy(args.out)
    except MicrobotError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
