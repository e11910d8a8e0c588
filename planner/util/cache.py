"""Where microbot keeps what it derives from a user's file (a mesh's clearance field, a
volume's centreline graph): beside the file in ``.microbot-cache/``, else in
``$XDG_CACHE_HOME/microbot`` or ``~/.cache/microbot``. Entries are named by the file's content
hash, so an edited file never meets a stale entry."""

from __future__ import annotations

import os
from pathlib import Path


def cache_dirs(source_path) -> list[Path]:
    """The folders where what is derived from ``source_path`` is cached, in order of
    preference."""
    dirs = [Path(source_path).parent / ".microbot-cache"]
    xdg = os.environ.get("XDG_CACHE_HOME")
    try:
        dirs.append(Path(xdg) / "microbot" if xdg else Path.home() / ".cache" / "microbot")
    except RuntimeError:  # no home folder: the file's own folder only
        pass
    return dirs
