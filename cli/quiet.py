"""A quiet first run: library warnings kept from the user, and one status line while numba
compiles the kernels (only the first run after an install compiles; later runs load them from
numba's cache).

:func:`hide_library_warnings` runs when the package is imported and imports nothing;
:func:`announce_compiles` runs when a command starts (``microbot.common.command``), before
any kernel can compile, so ``--help`` never imports numba. The notice goes to stderr, once per
process, only when stderr is a terminal and the command was not asked for ``--json`` (a script
that reads stdout sees nothing on stderr either).
"""

from __future__ import annotations

import sys
import warnings

#: The line shown while the kernels compile.
COMPILE_NOTICE = ("compiling microbot's kernels (numba; first run after an install only, "
                  "cached for later runs)…")
#: Packages whose warnings are theirs to fix, not the user's (numba's internal pedantic IR
#: checks ask the user to report numba's own code to numba).
LIBRARIES = ("numba", "llvmlite", "torch", "trimesh", "skimage", "nibabel", "nrrd", "tifffile",
             "scipy", "numpy", "gymnasium", "plotly", "matplotlib", "networkx", "pydantic",
             "typer", "safetensors", "manifold3d")

_state = {"listening": False, "shown": False}


def hide_library_warnings() -> None:
    """Ignore warnings raised from the :data:`LIBRARIES`' own modules (the CLI's process
    only: the package is the command line)."""
    for module in LIBRARIES:
        warnings.filterwarnings("ignore", module=module)
    # numba attributes some of its pedantic IR warnings to the kernel's own file (planner/...),
    # where the module filters cannot see them; their text says what they are. (Workers that
    # evaluate spawns import this package too, so they are covered from their first compile.)
    warnings.filterwarnings("ignore", message=r"(?s).*internal pedantic check")


def _wants_notice() -> bool:
    return "--json" not in sys.argv[1:] and sys.stderr is not None and sys.stderr.isatty()


def announce_compiles(show) -> None:
    """From now on, ``show(COMPILE_NOTICE)`` when numba first compiles a kernel (``show``
    prints one line on stderr; :data:`COMPILE_NOTICE`)."""
    if _state["listening"]:
        return
    _state["listening"] = True
    from numba.core import errors, event

    # numba attributes some of its warnings to the kernel's own file (planner/...), so the
    # module filter above misses them: ignore numba's own kinds as such.
    warnings.filterwarnings("ignore", category=errors.NumbaWarning)

    class Listener(event.Listener):
        def on_start(self, ev) -> None:
            if _state["shown"]:
                return
            _state["shown"] = True
            if _wants_notice():
                show(COMPILE_NOTICE)

        def on_end(self, ev) -> None:
            pass

    event.register("numba:compile", Listener())
