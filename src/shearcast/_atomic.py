# SPDX-License-Identifier: BSD-3-Clause
"""Atomic file output: write to a temporary file beside the target, then ``os.replace``.

A reader (or a resumed batch run) therefore sees either the complete old file, the complete
new file, or no file; never a half-written one, whatever kills the writer. ``os.replace`` is
atomic on POSIX and Windows when source and target are on the same file system, which a
temporary file in the target's own folder guarantees.
"""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Iterator
from pathlib import Path

__all__ = ["TEMP_MARKER", "atomic_path", "write_text_atomic"]

#: Every temporary file name contains this; a cleanup may delete such leftovers.
TEMP_MARKER = ".tmp-"


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path to write; move it onto ``path`` when the block succeeds.

    The temporary name keeps the target's suffix so that writers choosing the format from
    the extension (Pillow, imageio) still do. If the block raises (including
    ``KeyboardInterrupt``), the temporary file is removed and ``path`` is left untouched.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tag = f"{os.getpid()}-{secrets.token_hex(4)}"
    tmp = target.with_name(f".{target.stem}{TEMP_MARKER}{tag}{target.suffix}")
    try:
        yield tmp
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def write_text_atomic(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; return the path."""
    target = Path(path)
    with atomic_path(target) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return target
