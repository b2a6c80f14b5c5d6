"""Outputs that never read as complete when they are not: temporary name beside the target, rename.

Imports, replays, results, summaries and golden files are written under a temporary name in the
target's folder (``.NAME.partial.EXT``: hidden, marked, same file system) and renamed onto the
target only when the whole run succeeded; a failed or interrupted run removes its temporaries, so
the target is either the previous file or the complete new one. Several outputs of one run (the
results' parquet and CSV) are committed together: all or none. A write error becomes one
:class:`OutputError` naming the target file.

The live recorder does not go through here: its file must survive a crash where it is (for
``canopycorr info --repair``), so it writes in place.
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

from recorder.errors import RecorderError
from recorder.stopping import STOP

PARTIAL_MARK = ".partial"
_LIVE: set[Path] = set()  # temporaries of this process not yet committed or removed


class OutputError(RecorderError):
    """An output could not be written completely; the message names the file and the reason."""


def temporary_path(target: str | os.PathLike[str]) -> Path:
    """The temporary name of ``target``: ``DIR/.STEM.partial.EXT`` (extension kept for the writers)."""
    t = Path(target)
    return t.with_name(f".{t.stem}{PARTIAL_MARK}{t.suffix}")


def describe_os_error(error: OSError, path: Path) -> str:
    """``path: reason`` for a write error (no ``[Errno N]``; the target, not the temporary)."""
    return f"{path}: {error.strerror or error}"


def _remove(paths: list[Path]) -> None:
    for p in paths:
        with contextlib.suppress(OSError):
            p.unlink()
        _LIVE.discard(p)


def _remove_all_live() -> None:
    _remove(list(_LIVE))


STOP.before_abandon.append(_remove_all_live)


def write_back(path: str | os.PathLike[str]) -> threading.Thread:
    """Start writing ``path``'s data to disk now, on a thread of its own (an ``fdatasync``), so
    that the fsync of the commit that follows finds most of it there already.

    For an output that another thread writes as the run goes (the Rerun SDK's file sink): a short
    replay writes its recording faster than the system's own write-back starts (after about 30 s),
    so without this all of it would wait for the disk at the commit, the run's last step, with
    nothing else to do. An error here is left to the commit's fsync, which reports it. Returns
    the thread (nothing need wait for it).
    """

    def sync() -> None:
        with contextlib.suppress(OSError):
            _sync_file(path, os.fdatasync)

    thread = threading.Thread(target=sync, name="write-back", daemon=True)
    thread.start()
    return thread


def _sync_file(path: str | os.PathLike[str], sync: Callable[[int], None] = os.fsync) -> None:
    """``sync`` (fsync, fdatasync) the file at ``path``: its data on disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        sync(fd)
    finally:
        os.close(fd)


def _commit(temps: list[Path], targets: list[Path]) -> None:
    for tmp, target in zip(temps, targets, strict=True):
        if not tmp.exists():
            raise OutputError(f"{target}: nothing was written")
        try:
            _sync_file(tmp)  # the data on disk before the name points at it
        except OSError as e:
            raise OutputError(describe_os_error(e, target)) from None
    for tmp, target in zip(temps, targets, strict=True):
        try:
            os.replace(tmp, target)
        except OSError as e:
            raise OutputError(describe_os_error(e, target)) from None
        _LIVE.discard(tmp)


@contextlib.contextmanager
def atomic_outputs(*targets: str | os.PathLike[str], make_parents: bool = False) -> Iterator[list[Path]]:
    """Temporary paths for ``targets``, renamed onto them together when the block succeeds
    (``make_parents``: their folders are created first, else a missing one is the error).

    On any exception (a stop signal too) the temporaries are removed and the targets left as
    they were; an ``OSError`` about a temporary comes out as an :class:`OutputError` naming its
    target.
    """
    paths = [Path(t) for t in targets]
    for p in paths if make_parents else ():
        p.parent.mkdir(parents=True, exist_ok=True)
    temps = [temporary_path(p) for p in paths]
    _LIVE.update(temps)
    try:
        yield temps
        with STOP.shielded(", ".join(str(p) for p in paths)):
            _commit(temps, paths)
    except OSError as e:
        _remove(temps)
        named = [p for p, t in zip(paths, temps, strict=True) if e.filename in (str(t), t)]
        if named:  # about a temporary: say the target
            raise OutputError(describe_os_error(e, named[0])) from None
        raise
    except BaseException:
        _remove(temps)
        raise


def write_text(target: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` to ``target`` (its folder created) completely or not at all; a failure
    names ``target``."""
    out = Path(target)
    with atomic_outputs(out, make_parents=True) as (tmp,):
        try:
            tmp.write_text(text)
        except OSError as e:
            raise OutputError(describe_os_error(e, out)) from None
    return out
