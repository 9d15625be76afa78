"""File modes: formflight's outputs get the modes the process umask gives files the user makes.

``tempfile`` creates 0700 directories and 0600 files; every atomic write goes through a temporary name, so the
final modes are set here before the rename (0o666 & ~umask for files, 0o777 & ~umask for directories).
"""

from __future__ import annotations

import os
from pathlib import Path


def current_umask() -> int:
    """The process umask (read without changing it for longer than one call)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def new_file_mode() -> int:
    """The mode a new regular file gets under the current umask."""
    return 0o666 & ~current_umask()


def new_dir_mode() -> int:
    """The mode a new directory gets under the current umask."""
    return 0o777 & ~current_umask()


def chmod_like_new_file(path: str | Path) -> None:
    """Give a temporary file the mode of a file the user would make (before it is renamed into place)."""
    os.chmod(path, new_file_mode())
