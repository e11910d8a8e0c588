"""What every command shares: option parsing, the bad-input rule, JSON output and progress."""

from __future__ import annotations

import atexit
import functools
import gc
import json
import math
import os
import sys
from pathlib import Path
from typing import Any, Callable, Optional

import typer
from rich.console import Console
from rich.text import Text

from planner.errors import MicrobotError

# markup=False: file names, values and hints from users print literally ("bad[red].yaml",
# "pip install 'microbot[ray]'"); styles come only from Text objects built here.
err = Console(stderr=True, highlight=False, markup=False)
out = Console(highlight=False, markup=False)


#: The characters ``str.splitlines`` breaks at, written as escapes in an error line so that a
#: file name or value holding one (``"0\x1e"``) cannot split the message.
_LINE_BREAKS = {ord(c): c.encode("unicode_escape").decode("ascii")
                for c in "\n\r\v\f\x1c\x1d\x1e\x85\u2028\u2029"}


def report_error(message: str, label: str = "error") -> None:
    """One line on stderr: a bold red label, then the message as written (line breaks inside
    it, e.g. in a user's file name, shown as escapes)."""
    err.print(Text.assemble((f"{label}:", "bold red"), " ", message.translate(_LINE_BREAKS)),
              soft_wrap=True)


def fail(message: str) -> None:
    raise MicrobotError(message)


# Options that several commands share, declared once so that their help reads the same.
WORKERS_OPTION = typer.Option(None, "--workers", help="Worker processes for process/ray "
                              "(default: the CPU count).")
RAY_ADDRESS_OPTION = typer.Option(None, "--ray-address", envvar="RAY_ADDRESS",
                                  help="Join this Ray cluster instead of starting a local one.")
EXECUTOR_HELP = ("serial, process (local worker processes) or ray (a Ray cluster; pip "
                 "install 'microbot[ray]'). The results are identical.")
SEED_OPTION = typer.Option(0, "--seed", help="Seeds the robot's initial heading and its "
                           "Brownian noise (cells come from the scene's rbc.seed).")
CONTROLLER_OPTION = typer.Option("policy", "--controller", help="policy (the pretrained DDPG "
                                 "actor), greedy (turn toward the waypoint, blind) or potential "
                                 "(greedy's turn plus a repulsion from what the sensor sees).")
MODEL_OPTION = typer.Option(None, "--model", help="Policy file (default: the shipped "
                            "models/policy.safetensors).")
SPACING_OPTION = typer.Option(1.0, "--spacing", help="Lattice spacing h, a.")
LOOKAHEAD_OPTION = typer.Option(12.0, "--lookahead", help="Proxy-target look-ahead ℓ, a.")
MOVIE_OPTION = typer.Option(False, "--movie", help="Also write movie.gif (needs --out).")
PROXY_OPTION = typer.Option("sight", "--proxy", help="Proxy-target rule: sight (the first "
                            "guide point ℓ ahead, or the farthest one before it in a straight "
                            "line of sight when a cell or the wall is in the way) or lookahead "
                            "(docs/method.md §6 / the SI: always the point ℓ ahead).")
GLOBAL_MAP_OPTION = typer.Option("cells", "--global-map", help="What the global layer knows: "
                                 "cells (plan around every cell, the paper's setting) or "
                                 "vessel (plan on the vessel alone, as if the cells were never "
                                 "imaged; the robot still collides with them and meets them "
                                 "only through its sensor).")
GLOBAL_MODE_OPTION = typer.Option("auto", "--global-mode", help="How much lattice the global "
                                  "layer builds (docs/method.md §6): auto (the whole vessel's; "
                                  "at scale, a corridor along the route over a network's or "
                                  "tree's segment graph, or windows ahead of the robot along a "
                                  "single vessel, cells made only there), or force full, "
                                  "corridor or window (plan only) to compare them.")
REPLAN_EVERY_OPTION = typer.Option(None, "--replan-every", help="Also re-plan from the robot's "
                                   "position every N control steps (0: only when it stalls or "
                                   "strays). Default: 10 when the cells move (rbc.motion) and "
                                   "--global-map is cells, so the path goes round the cells "
                                   "where they are now; 0 otherwise.")
LOCAL_DETOUR_OPTION = typer.Option(None, "--local-detour", help="Override the local "
                                   "controller's detour: sensor (where the sensor image shows "
                                   "the straight way to the proxy blocked, fly toward a seen "
                                   "point on the shortest way round through its free voxels; "
                                   "docs/method.md §4) or none. Default: the policy file's "
                                   "(the shipped one: sensor); none for greedy and potential.")

FLOW_KNOWLEDGE_OPTION = typer.Option("exact", "--flow-knowledge", help="What the controllers are "
                                     "told of the flow: exact (the true u at the robot), "
                                     "estimated (from the tracked displacements over the last "
                                     "10 steps, lagging ~0.1 τ behind; docs/method.md §1) or "
                                     "none (still fluid assumed).")


#: ``--controller`` choices of ``evaluate`` and ``study``, and the controllers each one flies.
CONTROLLER_SETS = {
    "policy": ("policy",),
    "greedy": ("greedy",),
    "potential": ("potential",),
    "both": ("policy", "greedy"),
    "all": ("policy", "greedy", "potential"),
}


def check_choice(value: Optional[str], choices: tuple, option: str) -> None:
    """``value`` is one of ``choices`` (None: the option was not given), else exit 2."""
    if value is not None and value not in choices:
        fail(f"{option}: expected {', '.join(choices[:-1])} or {choices[-1]} (got {value!r})"
             if len(choices) > 1 else f"{option}: expected {choices[0]} (got {value!r})")


def check_executor(backend: Optional[str], workers: Optional[int],
                   option: str = "--backend") -> None:
    """The executor's name and worker count, as sweep commands take them."""
    from planner.evaluation.executors import BACKENDS

    if backend is not None and backend not in BACKENDS:
        fail(f"{option}: expected one of {', '.join(BACKENDS)} (got {backend!r})")
    if workers is not None and workers < 1:
        fail(f"--workers: must be >= 1 (got {workers})")


def check_flight(controller: str, max_steps: int, seed: int, movie: bool,
                 out_dir: Optional[Path]) -> None:
    """The options every command that flies a robot through the hierarchy takes."""
    from planner.local.controllers import CONTROLLERS

    check_choice(controller, CONTROLLERS, "--controller")
    if max_steps < 0:
        fail(f"--max-steps: must be >= 0 (got {max_steps})")
    if seed < 0:
        fail(f"--seed: must be >= 0 (got {seed})")
    if movie and out_dir is None:
        fail("--movie: needs --out DIR to write the movie into")


def loop_config(**knobs):
    """The :class:`~planner.hierarchy.LoopConfig` of a command's options, made before any slow
    work.

    Parameters
    ----------
    **knobs
        ``LoopConfig`` fields as the options give them (``proxy=``, ``global_map=``,
        ``replan_every=``, ``local_detour=``, ``flow_knowledge=``, ``lookahead=``, ``spacing=``,
        ``max_steps=``).

    Returns
    -------
    LoopConfig
        Checked by its own ``__post_init__``; a bad knob exits 2 with that check's message
        under the option's name (``--replan-every: must be >= 0 (got -1)``).
    """
    from planner.errors import LoopConfigError
    from planner.hierarchy import LoopConfig

    try:
        return LoopConfig(**knobs)
    except LoopConfigError as exc:  # its message starts with the knob as the option spells it
        fail(f"--{exc}")


def parse_vector(text: Optional[str], option: str, size: int = 3) -> Optional[tuple[float, ...]]:
    """``"x,y,z"`` → a tuple of ``size`` finite floats, or a clear error naming the option."""
    if text is None:
        return None
    parts = [p.strip() for p in str(text).split(",")]
    example = ",".join(["0"] * size)
    if len(parts) != size:
        fail(f"{option}: expected {size} comma-separated numbers like {example}, got {text!r}")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        fail(f"{option}: expected {size} comma-separated numbers like {example}, got {text!r}")
    if not all(math.isfinite(v) for v in values):
        fail(f"{option}: numbers must be finite, got {text!r}")
    return values


def check_positive(value: Optional[float], option: str, allow_zero: bool = False) -> None:
    if value is None:
        return
    if (value < 0) if allow_zero else (value <= 0):
        bound = ">= 0" if allow_zero else "> 0"
        fail(f"{option}: must be {bound} (got {value})")


def check_writable_dir(path: Optional[Path], option: str = "--out") -> None:
    """Fail before any work when an output folder could not be created or written."""
    if path is None:
        return
    path = Path(path)
    if path.exists() and not path.is_dir():
        fail(f"{option} {path}: exists and is not a folder")
    probe = path
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK | os.X_OK):
        fail(f"{option} {path}: cannot write there ({probe} is not writable)")


def check_writable_file(path: Optional[Path], option: str) -> None:
    if path is None:
        return
    path = Path(path)
    if path.is_dir():
        fail(f"{option} {path}: is a folder; give a file name")
    check_writable_dir(path.parent if str(path.parent) else Path("."), option)


def print_whole(renderable) -> None:
    """Print a table on stdout; off a terminal (a file, a CI log), at its natural width: there
    is no window to widen, and rich would cut every cell short to fit 80 columns."""
    natural = out.measure(renderable, options=out.options.update_width(10_000)).maximum
    if out.is_terminal or natural <= out.width:
        out.print(renderable)
    else:
        Console(width=natural, highlight=False, markup=False).print(renderable)


def emit(result: dict, as_json: bool, render: Callable[[dict], None]) -> None:
    """Print the result: one JSON object on stdout with ``--json``, else a human view."""
    if as_json:
        sys.stdout.write(json.dumps(_jsonable(result), allow_nan=False) + "\n")
        sys.stdout.flush()
    else:
        render(result)


def _jsonable(value: Any) -> Any:
    """JSON has no NaN or infinity: those become null."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if hasattr(value, "item") and callable(value.item):  # numpy scalars
        return _jsonable(value.item())
    return value


_exit_state = {"frozen_at_exit": False}


def freeze_at_exit() -> None:
    """Spare the process the collection of its cyclic garbage when it exits.

    Tearing numba down costs a command 0.2–0.4 s at exit (its compiled functions, typing
    contexts and LLVM objects hang in reference cycles, which the interpreter's last
    collections walk and free one by one), against ~1.5 s for a whole ``shortest-path``; the
    operating system reclaims the memory anyway. ``gc.freeze`` in an exit handler leaves the
    other handlers, file flushing and plain reference counting as they were: only objects in
    reference cycles are left to the operating system.
    """
    if not _exit_state["frozen_at_exit"]:
        _exit_state["frozen_at_exit"] = True
        atexit.register(gc.freeze)


def command(fn: Callable) -> Callable:
    """Wrap a command: user errors → one line on stderr and exit 2; no tracebacks."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from microbot.quiet import announce_compiles

        freeze_at_exit()
        announce_compiles(lambda line: err.print(line, style="dim"))
        try:
            return fn(*args, **kwargs)
        except MicrobotError as exc:
            report_error(str(exc))
            raise typer.Exit(2)
        except MemoryError:
            report_error("out of memory: try a coarser --spacing or a smaller scene")
            raise typer.Exit(2)
        except KeyboardInterrupt:
            err.print("interrupted")
            raise typer.Exit(130)
        except (typer.Exit, typer.Abort, SystemExit):
            raise
        except Exception as exc:  # a bug in microbot, not the user's input
            if os.environ.get("MICROBOT_DEBUG"):
                raise
            report_error(f"{type(exc).__name__}: {exc} (set MICROBOT_DEBUG=1 for a traceback)",
                         label="internal error")
            raise typer.Exit(1)

    return wrapper


class _NoProgress:
    """What :func:`progress` gives where no bar is shown: the calls of a rich ``Progress``
    that the commands make, doing nothing (rich.progress alone takes ~15 ms to import)."""

    def __enter__(self) -> "_NoProgress":
        return self

    def __exit__(self, *exc) -> None:
        return None

    def add_task(self, *args, **kwargs) -> int:
        return 0

    def update(self, *args, **kwargs) -> None:
        return None

    def advance(self, *args, **kwargs) -> None:
        return None


def progress(as_json: bool = False, transient: bool = True):
    """A rich progress bar on stderr, shown only when stderr is a terminal and the command
    does not print JSON (a script that reads stdout should see no bar on its stderr either)."""
    if as_json or not err.is_terminal:
        return _NoProgress()
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                               TimeElapsedColumn, TimeRemainingColumn)

    return Progress(
        TextColumn("{task.description}", style="bold", markup=False), BarColumn(), MofNCompleteColumn(),
        TimeElapsedColumn(), TimeRemainingColumn(), console=err, transient=transient,
    )


# Options shared by several commands, with the help text users see.
VESSEL_HELP = ("Scene file (YAML, docs/method.md §9: vessel, cells, flow, robot, start, target), "
               "or the name of a bundled scene (microbot scenes lists them).")
JSON_HELP = "Print exactly one JSON object on stdout and nothing else there."
