"""Reading a vessel's source file once: the stat, the in-process cache keyed by what the file
is now, and the read, with the errors a user can fix (shared by the mesh, centreline and
volume readers). Each reader words its own errors through ``fail(path, what)``."""

from __future__ import annotations

from collections import OrderedDict
from pathlib import Path
from typing import Any, Callable, Optional

from planner.errors import SceneError

Fail = Callable[[Path, str], SceneError]


class FileCache:
    """The last ``size`` results read from files, keyed by (absolute path, mtime, size, …): an
    edited file is a new key."""

    def __init__(self, size: int):
        self.size = size
        self._items: "OrderedDict[tuple, Any]" = OrderedDict()

    def key(self, path: Path, fail: Fail, *extra) -> tuple:
        """The key of ``path`` as it is now (``extra``: the reader's own parameters).

        Raises ``fail(path, ...)`` when the file is missing or cannot be looked at."""
        try:
            st = path.stat()
        except FileNotFoundError:
            raise fail(path, "does not exist") from None
        except OSError as exc:
            raise fail(path, f"cannot be read ({exc.strerror or exc})") from None
        return (str(path), st.st_mtime_ns, st.st_size) + tuple(extra)

    def get(self, key: tuple) -> Optional[Any]:
        hit = self._items.get(key)
        if hit is not None:
            self._items.move_to_end(key)
        return hit

    def put(self, key: tuple, value: Any) -> None:
        self._items[key] = value
        while len(self._items) > self.size:
            self._items.popitem(last=False)

    def clear(self) -> None:
        self._items.clear()

    def __len__(self) -> int:
        return len(self._items)


def read_source(path: Path, fail: Fail) -> bytes:
    """The file's bytes; ``fail(path, ...)`` for a folder, an unreadable or an empty file."""
    if not path.is_file():
        raise fail(path, "is not a file")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise fail(path, f"cannot be read ({exc.strerror or exc})") from None
    if not data.strip():
        raise fail(path, "is empty")
    return data
