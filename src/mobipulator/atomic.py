"""Outputs that are either wholly new or not there at all, and output paths checked up front.

Every file mobipulator writes goes through :func:`atomic_path`: the content is written to a
temporary file in the destination's own folder, flushed to disk (``fsync``) and renamed over the
destination with :func:`os.replace`, which POSIX makes atomic within one file system. A write
that fails half-way (disk full, ``ulimit -f``, Ctrl-C) leaves the old file intact and no
temporary behind. A set of files (the pictures of ``view`` and ``demo``) is rendered in a
staging folder and moved in by :func:`atomic_directory` once every file is complete: a failed
or interrupted render leaves the old files as they were.

:func:`check_output_file` and :func:`check_output_dir` refuse, before any work starts, a path
that cannot be written (an existing folder given as a file, a device such as ``/dev/full``, a
name too long for the file system, a folder under ``/proc``), so that a long run does not end
in a traceback.
"""

from __future__ import annotations

import atexit
import contextlib
import errno
import math
import os
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import IO, Any

from mobipulator.errors import InvalidValueError

__all__ = [
    "atomic_directory",
    "atomic_path",
    "atomic_text_stream",
    "atomic_write_bytes",
    "atomic_write_text",
    "check_output_dir",
    "check_output_file",
    "finite_json",
    "json_text",
]


#: Set by the command line's SIGINT/SIGTERM handler. A KeyboardInterrupt can be lost (Python
#: drops one raised in a finaliser or an import-lock callback, native code may swallow it): no
#: output is moved into place after a stop was asked for, unless the command handles the stop
#: on purpose (a live camera's Ctrl-C, a campaign keeping its rows: :func:`clear_stop`, or
#: ``atomic_path(..., after_stop=True)``).
_stop_requested = False


def request_stop() -> None:
    """Note that the process was asked to stop: no :func:`atomic_path` commits after this."""
    global _stop_requested
    _stop_requested = True


def stop_requested() -> bool:
    """True once :func:`request_stop` was called (until :func:`clear_stop`)."""
    return _stop_requested


def clear_stop() -> None:
    """Forget a stop request (the command line, when a command has ended)."""
    global _stop_requested
    _stop_requested = False


#: Temporary files and staging folders not yet moved into place or removed. A KeyboardInterrupt
#: can land where no ``except`` of this module sees it (in ``contextlib``'s ``__exit__``, before
#: the generator resumes): :func:`remove_temporaries` (run by the command line when a command
#: ends, and at exit) removes what is left, so that no temporary file survives the process.
_live: set[Path] = set()


def remove_temporaries() -> None:
    """Remove every temporary file and staging folder this process has not committed."""
    with _critical():
        for p in list(_live):
            if p.is_dir():
                import shutil

                shutil.rmtree(p, ignore_errors=True)
            else:
                with contextlib.suppress(OSError):
                    p.unlink()
            _live.discard(p)


atexit.register(remove_temporaries)


def _fsync_dir(folder: Path) -> None:
    """Make a rename in ``folder`` durable (best effort: not every file system allows it)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


#: Depth of the critical sections (a temporary file being created, committed or removed) and
#: whether a stop arrived inside one (see :func:`stop_now`).
_critical_depth = 0
_deferred_stop = False


def stop_now() -> bool:
    """For a SIGINT/SIGTERM handler: True to raise KeyboardInterrupt now; False when a
    temporary file is being created, moved or removed, in which case the stop is raised as
    soon as that is done (so that no temporary file is left behind by a badly timed Ctrl-C)."""
    global _deferred_stop
    if _critical_depth:
        _deferred_stop = True
        return False
    return True


@contextlib.contextmanager
def _critical() -> Iterator[None]:
    """A critical section: a stop that arrives inside it (through a handler that asks
    :func:`stop_now`, as the command line's does) is raised when it ends."""
    global _critical_depth, _deferred_stop
    _critical_depth += 1
    try:
        yield
    finally:
        _critical_depth -= 1
        if _critical_depth == 0 and _deferred_stop:
            _deferred_stop = False
            raise KeyboardInterrupt


@contextlib.contextmanager
def atomic_path(path: str | Path, *, after_stop: bool = False) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success rename it over ``path``.

    The temporary file keeps ``path``'s suffix (matplotlib and pillow pick the format from it).
    Parent folders are created. On an exception (Ctrl-C and SIGTERM included, whenever they
    arrive) the temporary file is removed, ``path`` is left as it was and the exception
    propagates. After a stop request (:func:`request_stop`) nothing is moved into place unless
    ``after_stop`` (what a campaign's table does: the rows finished before Ctrl-C are kept).
    """
    import tempfile  # here, not at the top: every start of the command line imports this module

    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp: Path | None = None
    try:
        with _critical():
            fd, tmp_name = tempfile.mkstemp(
                prefix=f".{target.name[:40]}.", suffix=f".tmp{target.suffix}", dir=target.parent
            )
            os.close(fd)
            tmp = Path(tmp_name)
            _live.add(tmp)
        yield tmp
        if _stop_requested and not after_stop:  # a stop asked for: the output is incomplete
            raise KeyboardInterrupt
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        # mkstemp makes the file 0600; an output file gets the usual permissions.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        with _critical():
            os.replace(tmp, target)
            _live.discard(tmp)
            tmp = None
    except BaseException:
        if tmp is not None:
            with _critical(), contextlib.suppress(OSError):
                tmp.unlink()
                _live.discard(tmp)
        raise
    _fsync_dir(target.parent)


@contextlib.contextmanager
def atomic_text_stream(path: str | Path) -> Iterator[IO[str]]:
    """A text file to write a stream into (JSON Lines), renamed over ``path`` when it closes.

    What a stream writes goes to a new temporary file: an error before the end (exit 2)
    leaves the old ``path`` as it was, never truncated. A KeyboardInterrupt caught inside the
    ``with`` block (a live camera stopped with Ctrl-C) still ends it normally, so the lines
    written so far are kept.
    """
    with atomic_path(path) as tmp, tmp.open("w", encoding="utf-8") as fh:
        yield fh


def finite_json(value: Any) -> Any:
    """``value`` with every NaN or infinite float (numpy's too) replaced by None (JSON null).

    JSON has no NaN: ``json.dumps`` would write the bare word ``NaN``, which no strict reader
    accepts. A measurement that is not a finite number is "not measured".
    """
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, Mapping):
        return {str(k): finite_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_json(v) for v in value]
    if isinstance(value, int):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    tolist = getattr(value, "tolist", None)  # numpy arrays and scalars (numpy not imported)
    if callable(tolist):
        return finite_json(tolist())
    return value


def json_text(value: Any, indent: int | None = None) -> str:
    """Strict JSON text of ``value`` (non-finite numbers as null; never NaN or Infinity)."""
    import json  # here: every start of the command line imports this module

    return json.dumps(finite_json(value), indent=indent, allow_nan=False)


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; returns ``path``."""
    target = Path(path)
    with atomic_path(target) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return target


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns ``path``."""
    target = Path(path)
    with atomic_path(target) as tmp:
        tmp.write_bytes(data)
    return target


@contextlib.contextmanager
def atomic_directory(path: str | Path) -> Iterator[Path]:
    """Yield a staging folder to fill; on success its files replace their namesakes in ``path``.

    The staging folder is a hidden folder inside ``path`` (same file system, so the moves are
    renames); everything is rendered there first, then moved in with :func:`os.replace`, a few
    microseconds for all files. An exception while filling (a failed render, Ctrl-C) removes the
    staging folder and leaves ``path`` as it was. Other files in ``path`` are never touched, so
    ``-o .`` is safe.
    """
    import tempfile

    target = Path(path)
    target.mkdir(parents=True, exist_ok=True)
    stage: Path | None = None
    try:
        with _critical():
            stage = Path(tempfile.mkdtemp(prefix=".mobipulator-staging.", dir=target))
            _live.add(stage)
        yield stage
        if _stop_requested:
            raise KeyboardInterrupt
        for f in sorted(stage.iterdir()):
            with open(f, "rb+") as fh:
                os.fsync(fh.fileno())
        for f in sorted(stage.iterdir()):
            os.replace(f, target / f.name)
    finally:
        if stage is not None:
            import shutil

            with _critical():
                shutil.rmtree(stage, ignore_errors=True)
                _live.discard(stage)
    _fsync_dir(target)


def _nearest_existing(p: Path) -> Path:
    q = p
    while not q.exists() and q != q.parent:
        q = q.parent
    return q


def _probe(folder: Path) -> None:
    """Create and remove a file in ``folder``: the one test every file system answers truly."""
    import tempfile

    fd, name = tempfile.mkstemp(prefix=".mobipulator-probe.", dir=folder)
    os.close(fd)
    os.unlink(name)


def _refuse(field: str, p: Path, what: str, why: str) -> InvalidValueError:
    return InvalidValueError(field, str(p), f"{what} ({why})")


def _check_name(field: str, p: Path, what: str) -> None:
    for part in p.parts:
        if len(os.fsencode(part)) > 255:
            raise _refuse(field, p, what, os.strerror(errno.ENAMETOOLONG))
    if len(os.fsencode(str(p.absolute()))) > 4095:
        raise _refuse(field, p, what, os.strerror(errno.ENAMETOOLONG))


def _check_parent(field: str, p: Path, what: str) -> None:
    base = _nearest_existing(p.absolute().parent)
    if not base.is_dir():
        raise _refuse(field, p, what, f"{base} is not a folder")
    try:
        _probe(base)
    except OSError as exc:
        raise _refuse(field, p, what, f"cannot create files in {base}: {exc.strerror}") from None


def check_output_file(path: str | Path, field: str) -> Path:
    """Refuse, as bad input naming ``field``, a file path that cannot be written atomically.

    Accepted: a regular file (replaced) or a new name in a folder that exists or can be created.
    Refused: an existing folder, a device, pipe or socket (``/dev/full``: an atomic rename would
    replace the device node), a name longer than the file system allows, a place where no file
    can be created.
    """
    p = Path(path)
    what = "a writable file path"
    if str(path) == "" or p.name in ("", ".", ".."):
        raise _refuse(field, p, what, "no file name")
    _check_name(field, p, what)
    if p.is_dir():
        raise _refuse(field, p, what, "it is an existing folder")
    if p.exists() and not p.is_file():
        raise _refuse(field, p, what, "it exists and is not a regular file")
    _check_parent(field, p, what)
    return p


def check_output_dir(path: str | Path, field: str) -> Path:
    """Refuse, as bad input naming ``field``, a folder path that cannot be written into."""
    p = Path(path)
    what = "a folder that can be written"
    if str(path) == "":
        raise _refuse(field, p, what, "no folder name")
    _check_name(field, p, what)
    if p.exists() and not p.is_dir():
        raise _refuse(field, p, what, "it exists and is not a folder")
    if p.is_dir():
        try:
            _probe(p)
        except OSError as exc:
            raise _refuse(field, p, what, f"cannot create files in it: {exc.strerror}") from None
    _check_parent(field, p, what)
    return p
