"""Which drives a batch runs: files, folders (every ``*.mcap`` inside, sorted) and globs."""

from __future__ import annotations

import glob
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from replay.batch.errors import BatchError

#: Characters a drive's name keeps; any other becomes ``_`` (the name is a folder and file name,
#: and a hive partition value: ``results/drive=<name>/``).
_UNSAFE = re.compile(r"[^A-Za-z0-9._+-]")


@dataclass(frozen=True)
class DriveSpec:
    """One drive of a batch: its name (the file's stem, made safe), path and size in bytes."""

    name: str
    path: Path
    size_bytes: int


def drive_name(path: Path) -> str:
    """The file's stem with every character but letters, digits and ``._+-`` replaced by ``_``."""
    return _UNSAFE.sub("_", path.stem) or "_"


def _expand(pattern: str) -> list[Path]:
    p = Path(pattern)
    if p.is_dir():
        return sorted(q for q in p.glob("*.mcap") if q.is_file())
    if p.exists():
        return [p]
    if glob.has_magic(pattern):
        return sorted(Path(q) for q in glob.glob(pattern, recursive=True) if Path(q).is_file())
    raise BatchError(f"{pattern}: no such file or folder")


def find_drives(patterns: Sequence[str]) -> list[DriveSpec]:
    """Every drive the patterns name, in the order given (folders and globs sorted), each once.

    A drive named twice (the same file by two patterns) runs once; two different files with one
    name would write over each other's outputs, so they are an error naming both.
    """
    seen: dict[Path, DriveSpec] = {}
    by_name: dict[str, Path] = {}
    for pattern in patterns:
        for path in _expand(pattern):
            real = path.resolve()
            if real in seen:
                continue
            name = drive_name(path)
            if name in by_name:
                raise BatchError(
                    f"two drives are named {name!r}: {by_name[name]} and {path} (their outputs would "
                    "collide; rename one)"
                )
            by_name[name] = path
            seen[real] = DriveSpec(name, path, path.stat().st_size)
    if not seen:
        raise BatchError(f"no drive found in {' '.join(patterns) or '(nothing given)'} (folders: *.mcap)")
    return list(seen.values())
