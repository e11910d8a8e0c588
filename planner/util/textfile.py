"""Reading a user's input file with one-line errors (a missing file, a folder, bad bytes, bad
JSON), raised as the caller's error class so each command reports them its own way."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def read_text(path: Path, kind: str, error: type[Exception]) -> str:
    """The text of ``path``; ``error("{path}: no such {kind}")`` and the like on failure."""
    try:
        return Path(path).read_text()
    except FileNotFoundError:
        raise error(f"{path}: no such {kind}") from None
    except IsADirectoryError:
        raise error(f"{path}: is a folder, not a {kind}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"{path}: cannot be read ({exc.__class__.__name__})") from None


def read_json(path: Path, kind: str, error: type[Exception]) -> Any:
    """The parsed JSON document of ``path`` (errors as :func:`read_text`, and
    ``"{path}: not valid JSON at line N"``)."""
    text = read_text(path, kind, error)
    try:
        return json.loads(text)
    except ValueError as exc:
        line = getattr(exc, "lineno", None)
        where = f" at line {line}" if line is not None else ""
        raise error(f"{path}: not valid JSON{where}") from None
