"""Operating-system failures as user-facing errors: one line naming the path and the reason.

A full disk, a file-size limit, a missing permission or a results path that is a file are not bugs: the CLI
prints them as `error: <path>: <reason>` and exits 1 instead of showing a traceback.
"""

from __future__ import annotations

import errno
import os
import re
from pathlib import Path

# pyarrow puts the errno in its message ("... Detail: [errno 28] No space left on device") and not always in
# OSError.errno; this finds it there.
_ERRNO_IN_TEXT = re.compile(r"\[errno (\d+)\]", re.IGNORECASE)


class OutputError(Exception):
    """A file or directory accplat had to write could not be written; str() is the one line to print."""

    def __init__(self, path: Path | str, reason: str):
        """`path`: the final name the output was meant to have (never a temp file's); `reason`: why not."""
        super().__init__(f"{path}: {reason}")
        self.path = Path(path)
        self.reason = reason


def os_reason(error: OSError) -> str:
    """The operating system's words for an OSError ("No space left on device"), whoever raised it."""
    code = error.errno
    if code is None:
        found = _ERRNO_IN_TEXT.search(str(error))
        code = int(found.group(1)) if found else None
    if code is not None:
        return os.strerror(code)
    return error.strerror or str(error) or type(error).__name__


def describe(error: OSError) -> str:
    """One line for an OSError raised outside a write: its path (when it has one) and the reason."""
    reason = os_reason(error)
    return f"{error.filename}: {reason}" if error.filename else reason


def reserve(path: Path, nbytes: int) -> None:
    """Check that `nbytes` fit in the empty file at `path`: allocate them, then truncate back to empty.

    Raises the OSError of a full disk, a quota or a file-size limit (ENOSPC, EDQUOT, EFBIG) before a writer
    that handles them badly starts; skipped where the file system (or the OS) cannot preallocate.
    """
    if not hasattr(os, "posix_fallocate"):
        return
    fd = os.open(path, os.O_WRONLY)
    try:
        try:
            os.posix_fallocate(fd, 0, max(1, int(nbytes)))
        except OSError as e:
            if e.errno not in (errno.EOPNOTSUPP, errno.EINVAL, errno.ENOSYS):
                raise
        os.ftruncate(fd, 0)
    finally:
        os.close(fd)


def probe_write(path: Path, nbytes: int = 1 << 16) -> None:
    """Append `nbytes` zeros to `path` and sync: raises the OSError that a full disk, a quota or a file-size
    limit gives, and nothing otherwise. For a writer that failed without saying why (rerun's file sink)."""
    with open(path, "ab") as f:
        f.write(bytes(nbytes))
        f.flush()
        os.fsync(f.fileno())
