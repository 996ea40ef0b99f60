"""Atomic file writes: write to a temporary file beside the target, then rename over it.

A crash or an exception mid-write never leaves a half-written file, and never destroys the
file that was there before.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import BinaryIO, Callable


def atomic_write(path: str | Path, write: Callable[[BinaryIO], None]) -> Path:
    """Call `write(f)` on a temporary binary file in `path`'s folder and rename it to `path`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def check_out_dir(path: str | Path, option: str = "--out") -> Path:
    """Make sure results can be written into folder `path` before any work starts, creating
    nothing: it must be a folder or not exist yet, under a folder we can write into (probed with
    a temporary file, so a read-only file system is caught too); else a ConfigError naming
    `option` and the fix."""
    from nav.errors import ConfigError

    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{option} {path} is an existing file, not a folder: choose a folder for the results "
                          f"(or remove the file)")
    base = path
    while not base.exists():
        base = base.parent
    if not base.is_dir():
        raise ConfigError(f"{option} {path} cannot be written ({base} is a file, not a folder): choose a folder "
                          f"you can write into")
    try:
        fd, probe = tempfile.mkstemp(dir=base, prefix=".write-check.")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ConfigError(f"{option} {path} cannot be written ({exc.strerror or exc}): choose a folder you can write "
                          f"into") from None
    return path


def check_out_file(path: str | Path, option: str = "--out") -> Path:
    """As `check_out_dir` for a file's folder, and `path` itself must not be a folder."""
    from nav.errors import ConfigError

    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"{option} {path} is a folder: give a file name, e.g. {path / 'teach_map.npz'}")
    check_out_dir(path.parent, option)
    return path
