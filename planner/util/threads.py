"""One torch thread per worker, without importing torch where no network runs."""

from __future__ import annotations

import os
import sys


def one_torch_thread() -> None:
    """Give torch one intra-op thread in this process: now where torch is loaded, else when it
    loads (it sizes its pool from ``OMP_NUM_THREADS`` then), so that a job flying only the
    classical controllers never pays torch's import (~1.5 s)."""
    torch = sys.modules.get("torch")
    if torch is None:
        os.environ["OMP_NUM_THREADS"] = "1"
    else:
        torch.set_num_threads(1)
