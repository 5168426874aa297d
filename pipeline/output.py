"""Writing results: atomically, so that a failure never leaves a half-written file.

Every file is written to a temporary file in its own folder (``.NAME.PID.XXXX.tmp``) and renamed
over the target. Files that belong together (``schedule.json`` and ``report.html``) are written
as one unit by :func:`write_files`: under an exclusive lock on the folder (``flock``, so two runs
into one folder take turns), all temporary files first, then the renames with SIGINT and SIGTERM
held back, so that an interrupt cannot fall between them. Temporary files left by killed runs
(their process is gone) are removed by the next write into the folder. Nothing is written after
Ctrl-C or SIGTERM, even if an import swallowed the interrupt (:mod:`pipeline.processes`).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np
import orjson

from .errors import InputError

__all__ = ["write_atomic", "write_files", "write_json", "json_text"]


def _folder(path: Path) -> Path:
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(f"output folder {str(folder)!r} does not exist")
    return folder


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove_stale(folder: Path) -> None:
    """Remove the temporary files of writers that are no longer running."""
    for tmp in folder.glob(".*.tmp"):
        parts = tmp.name.split(".")
        pid = next((int(p) for p in parts if p.isdigit()), None)
        if pid is not None and pid != os.getpid() and not _alive(pid):
            try:
                tmp.unlink()
            except OSError:
                pass


def _temporary(path: Path, text: str) -> str:
    """Write ``text`` to a new temporary file beside ``path``; its name."""
    folder = _folder(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise InputError(f"cannot write to {str(folder)!r}: {exc.strerror}") from exc
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it private; give the file ordinary permissions
    except BaseException as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise InputError(f"cannot write {str(path)!r}: {exc.strerror or exc}") from exc
        raise
    return tmp


def write_files(files: dict) -> list[Path]:
    """Write several files as one unit: each atomically, all or none replaced, one writer at a time.

    Parameters
    ----------
    files : dict
        ``{path: text}``; the paths may be in different folders, each folder is locked.

    Raises
    ------
    InputError
        When a folder does not exist or a file cannot be written (a full disk, a directory in
        the way); no target has been replaced then.
    pipeline.processes.Interrupted
        When Ctrl-C or SIGTERM arrived before the renames (no target replaced).
    """
    import fcntl
    import signal

    from .processes import check_interrupted

    items = [(Path(p), text) for p, text in files.items()]
    paths = [p for p, _ in items]
    folders = sorted({str(_folder(p).resolve()) for p in paths})
    locks = []
    tmps: list[str] = []
    try:
        for f in folders:
            fd = os.open(f, os.O_RDONLY)
            locks.append(fd)
            fcntl.flock(fd, fcntl.LOCK_EX)
            _remove_stale(Path(f))
        check_interrupted()
        for p in paths:
            if p.is_dir():
                raise InputError(f"cannot write {str(p)!r}: a folder of that name is in the way")
        for p, text in items:
            tmps.append(_temporary(p, text))
        check_interrupted()
        held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        try:
            for tmp, p in zip(tmps, paths):
                try:
                    os.replace(tmp, p)
                except OSError as exc:
                    raise InputError(f"cannot write {str(p)!r}: {exc.strerror or exc}") from exc
            tmps = []
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)
    finally:
        for tmp in tmps:
            if os.path.exists(tmp):
                os.unlink(tmp)
        for fd in locks:
            os.close(fd)
    return paths


def write_atomic(path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename.

    Raises
    ------
    InputError
        When the folder does not exist or the file cannot be written.
    """
    return write_files({Path(path): text})[0]


PRETTY_JSON_LIMIT = 1_000_000
"""Characters: JSON up to this size is written indented; larger files compactly (the indenting
encoder is pure Python, ten times slower, and a schedule of thousands of facets is not read by
eye)."""


def json_text(data) -> str:
    """The JSON text of ``data``, indented by 2 when it is small, with a final newline.

    Encoded by orjson (a schedule of thousands of facets is megabytes: 0.02 s instead of the
    standard library's 0.4 s); numbers are written in their shortest round-trip form. Standard
    JSON has no infinities or NaN: orjson would write them as ``null``, so data holding one is
    encoded by the standard library as before (``Infinity``, ``NaN``), never silently changed.
    """
    if _finite(data):
        text = orjson.dumps(data, option=orjson.OPT_NON_STR_KEYS | orjson.OPT_SERIALIZE_NUMPY).decode()
        if len(text) <= PRETTY_JSON_LIMIT:
            text = orjson.dumps(data, option=orjson.OPT_NON_STR_KEYS | orjson.OPT_SERIALIZE_NUMPY
                                | orjson.OPT_INDENT_2).decode()
        return text + "\n"
    text = json.dumps(data, separators=(",", ":"))
    if len(text) <= PRETTY_JSON_LIMIT:
        text = json.dumps(data, indent=2)
    return text + "\n"


def _finite(x) -> bool:
    """Whether every number in nested dicts, lists and tuples is finite (numpy arrays included)."""
    t = type(x)
    if t is dict:
        return all(_finite(v) for v in x.values())
    if t is list or t is tuple:
        for v in x:
            tv = type(v)
            if tv is float:
                if not math.isfinite(v):
                    return False
            elif not (tv is int or tv is str or tv is bool or v is None) and not _finite(v):
                return False
        return True
    if isinstance(x, float):
        return math.isfinite(x)
    if isinstance(x, np.ndarray):
        return x.dtype.kind not in "fc" or bool(np.isfinite(x).all())
    if isinstance(x, dict):
        return all(_finite(v) for v in x.values())
    if isinstance(x, (list, tuple)):
        return all(_finite(v) for v in x)
    return True


def write_json(path, data) -> Path:
    """:func:`write_atomic` of :func:`json_text`."""
    return write_atomic(path, json_text(data))
