"""Outputs are written to a temporary sibling and renamed into place, so no reader (and no run
killed half-way) ever sees a half-written file or directory.

A file is replaced in one rename. A directory cannot be renamed over a non-empty one, so its swap
takes three steps: the old one is renamed aside, the new one renamed in, the old one deleted. A
kill between the steps leaves the aside copy, which the next write of the same path resolves
first (`recover`): with the new one in place it is deleted, else it is renamed back.

A write the system refuses (a full disk or quota, no permission, a read-only file system) stops in
one line naming the output and the reason (`WriteRefused`), with the temporary removed and the old
output in place:

    runs/quick/dense-state/hammer-v3/seed0/checkpoints: no space left on device while writing the checkpoints
"""

from __future__ import annotations

import errno
import os
import shutil
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path

# The errors of a write that the system refuses for want of a resource, in words.
_REFUSALS = {
    errno.ENOSPC: "no space left on device",
    errno.EDQUOT: "disk quota exceeded",
    errno.EACCES: "permission denied",
    errno.EROFS: "read-only file system",
    errno.EFBIG: "file too large for this process's limit (ulimit -f) or the file system",
    errno.ENOTDIR: "a file stands where a folder of the path should be",
}
# What a failed writer's folder is asked to take, to learn the system's reason (`_refusal`): more than a
# page or block, the most a full disk can have left after a writer filled it.
_PROBE_BYTES = 1 << 16


class WriteRefused(ValueError):
    """The system refused a write; one line naming the output and why. A ValueError, so that every
    entry point prints it as its one line of error."""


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
def refused_writes(path: str | Path, what: str = "it") -> Iterator[None]:
    """Within the block, an OSError of a refused write (`_REFUSALS`) becomes one `WriteRefused` line
    naming `path` and `what` was being written; other errors pass unchanged."""
    try:
        yield
    except OSError as error:
        if error.errno not in _REFUSALS:
            raise
        raise WriteRefused(f"{path}: {_REFUSALS[error.errno]} while writing {what}") from None


def _refusal(tmp: Path) -> OSError | None:
    """Why the system refuses writes where `tmp` is, if it does: asked by writing there. torch.save
    reports a full disk as `unexpected pos 790144 vs 790032` and safetensors in an error type of its
    own; a write of our own gets the system's errno."""
    probe = tmp / ".probe" if tmp.is_dir() else tmp
    try:
        with open(probe, "ab") as file:
            file.write(bytes(_PROBE_BYTES))
    except OSError as error:
        return error
    return None


@contextmanager
def replacing(path: str | Path, what: str = "it") -> Iterator[Path]:
    """Yields a temporary path to write `path`'s new content to (a file or a directory, its suffix
    kept for writers that pick a format from it); it replaces `path` when the block succeeds and is
    removed when the block fails. A refused write (`refused_writes`) names `what` is written."""
    path = Path(path)
    tmp, old = _siblings(path)
    _check_not_dangling(path, what)
    with refused_writes(path, what):
        path.parent.mkdir(parents=True, exist_ok=True)
        recover(path)
        try:
            yield tmp
            if tmp.is_dir() and path.exists():
                os.replace(path, old)
                try:
                    os.replace(tmp, path)
                except OSError:
                    os.replace(old, path)
                    raise
                _remove(old)
            else:
                os.replace(tmp, path)
        except Exception as error:
            # A writer that hides the system's error: ask the system, before the temporary frees its space.
            refusal = None if isinstance(error, OSError) else _refusal(tmp)
            _remove(tmp)
            if refusal is not None and refusal.errno in _REFUSALS:
                raise refusal from None
            raise
        except BaseException:
            _remove(tmp)
            raise


def replace_together(writers: dict[Path, tuple[str, Callable[[Path], None]]]) -> None:
    """`replacing` for several outputs that belong together, such as a run's checkpoints and its log: each
    path -> (what it is, a function that writes its new content to the temporary path it is given). Only once
    every one has been written are they renamed into place, one after the other. A write that fails or is
    refused (named by its own output) leaves every old output as it was; what is left to go wrong after it
    is a rename within the folder the output already has."""
    with ExitStack() as stack:
        for path, (what, write) in writers.items():
            write(stack.enter_context(replacing(path, what)))


def _check_not_dangling(path: Path, what: str) -> None:
    if path.is_symlink() and not path.exists():  # os.replace would fail on it with a traceback of its own
        raise WriteRefused(f"{path}: a symbolic link to {os.readlink(path)}, which does not exist; remove the link or "
                           f"restore its target, then write {what} again")  # fmt: skip


def check_writable(outputs: dict[str | Path, str]) -> None:
    """Before any compute, or before the first of several outputs is replaced: each output (path -> what it
    is) can be written where it goes, asked by writing a probe file in its nearest existing folder, so that
    a refused write stops in one line with every old output in place. No folder is made."""
    for path, what in outputs.items():
        path = Path(path)
        _check_not_dangling(path, what)
        folder = next(parent for parent in path.parents if parent.exists())
        probe = folder / f".{path.name}.probe"
        with refused_writes(path, what):
            if not folder.is_dir():
                raise NotADirectoryError(errno.ENOTDIR, os.strerror(errno.ENOTDIR), str(folder))
            probe.write_bytes(bytes(1))
            probe.unlink()


def write_text(path: str | Path, text: str, what: str = "it") -> Path:
    with replacing(path, what) as tmp:
        tmp.write_text(text)
    return Path(path)
