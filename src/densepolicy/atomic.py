"""Outputs are written to a temporary sibling and renamed into place, so no reader (and no run
killed half-way) ever sees a half-written file or directory.

A file is replaced in one rename. A directory cannot be renamed over a non-empty one, so its swap
takes three steps: the old one is renamed aside, the new one renamed in, the old one deleted. A
kill between the steps leaves the aside copy, which the next write of the same path resolves
first (`recover`): with the new one in place it is deleted, else it is renamed back.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


def _siblings(path: Path) -> tuple[Path, Path]:
    """(the new content's temporary, the old content's aside copy), both hidden, the suffix kept."""
    return path.with_name(f".{path.stem}.tmp{path.suffix}"), path.with_name(f".{path.stem}.old{path.suffix}")


def recover(path: str | Path) -> None:
    """Finish or undo a directory swap that a kill interrupted, and drop a stale temporary."""
    path = Path(path)
    tmp, old = _siblings(path)
    if old.exists():
        if path.exists():
            _remove(old)  # killed after the new one was in: only the deletion was left
        else:
            os.replace(old, path)  # killed between the two renames: the old one goes back
    _remove(tmp)


@contextmanager
def replacing(path: str | Path) -> Iterator[Path]:
    """Yields a temporary path to write `path`'s new content to (a file or a directory, its suffix
    kept for writers that pick a format from it); it replaces `path` when the block succeeds and is
    removed when the block fails."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    recover(path)
    tmp, old = _siblings(path)
    try:
        yield tmp
    except BaseException:
        _remove(tmp)
        raise
    if tmp.is_dir() and path.exists():
        os.replace(path, old)
        os.replace(tmp, path)
        _remove(old)
    else:
        os.replace(tmp, path)


def write_text(path: str | Path, text: str) -> Path:
    with replacing(path) as tmp:
        tmp.write_text(text)
    return Path(path)
