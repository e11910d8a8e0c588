"""A quiet first run: library warnings kept from the user, and one status line while numba
compiles the kernels (only the first run after an install compiles; later runs load them from
numba's cache).

:func:`install` runs when the package is imported, before any kernel can compile. The compile
notice goes to stderr, once per process, only when stderr is a terminal and the command was not
asked for ``--json`` (a script that reads stdout sees nothing on stderr either).
"""

from __future__ import annotations

import sys
import warnings

#: The line shown while the kernels compile.
COMPILE_NOTICE = ("compiling microbot's kernels (numba; first run after an install only, "
                  "cached for later runs)…")

_shown = False


def _wants_notice() -> bool:
    return "--json" not in sys.argv[1:] and sys.stderr is not None and sys.stderr.isatty()


def _on_compile() -> None:
    global _shown
    if _shown:
        return
    _shown = True
    if _wants_notice():
        from microbot.common import err

        err.print(COMPILE_NOTICE, style="dim")


def install() -> None:
    """Hide third-party warnings (numba's internal pedantic checks among them: they ask the
    user to report numba's own IR to numba) and announce the first kernel compile."""
    # Only warnings raised from other packages' code: microbot's own never use the module.
    for module in ("numba", "llvmlite", "torch", "trimesh", "skimage", "nibabel", "nrrd",
                   "tifffile", "scipy", "numpy", "gymnasium", "plotly", "matplotlib",
                   "networkx", "pydantic", "typer", "safetensors", "manifold3d"):
        warnings.filterwarnings("ignore", module=module)
    try:
        from numba.core import errors, event
    except ImportError:  # pragma: no cover - numba is a dependency
        return
    warnings.filterwarnings("ignore", category=errors.NumbaWarning)

    class Listener(event.Listener):
        def on_start(self, ev) -> None:
            _on_compile()

        def on_end(self, ev) -> None:
            pass

    event.register("numba:compile", Listener())
