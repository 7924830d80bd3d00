"""Whole files or none: the one atomic writer, and the folder fsync it ends with."""
from __future__ import annotations

import os
import tempfile


def atomic_write(path: str, data: bytes, prefix: str = ".tmp-") -> None:
    """Write a whole file or nothing: temp file in the same folder, fsync, rename, then
    fsync the folder so the rename itself survives a crash."""
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=prefix)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    fsync_folder(folder)


def fsync_folder(folder: str) -> None:
    """fsync a folder so a rename or append in it survives a crash (best effort)."""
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
