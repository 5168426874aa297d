"""Writing results: atomically, so that a failure never leaves a half-written file."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from .errors import InputError

__all__ = ["write_atomic", "write_json"]


def write_atomic(path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename.

    Raises
    ------
    InputError
        When the folder does not exist or cannot be written.
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(f"output folder {str(folder)!r} does not exist")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise InputError(f"cannot write to {str(folder)!r}: {exc.strerror}") from exc
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it private; give the file ordinary permissions
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


PRETTY_JSON_LIMIT = 1_000_000
"""Characters: JSON up to this size is written indented; larger files compactly (the indenting
encoder is pure Python, ten times slower, and a schedule of thousands of facets is not read by
eye)."""


def write_json(path, data) -> Path:
    """:func:`write_atomic` of ``json.dumps(data)``, indented by 2 when it is small."""
    text = json.dumps(data, separators=(",", ":"))
    if len(text) <= PRETTY_JSON_LIMIT:
        text = json.dumps(data, indent=2)
    return write_atomic(path, text + "\n")
