"""Atomic file writes: write to a temporary file in the target's folder, then rename.

A reader never sees a half-written file, and a failed write leaves the old file (if any) and
no temporary file behind.
"""

from __future__ import annotations

import os
import uuid
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_path(path):
    """Yield a temporary path beside `path`; on success rename it onto `path`, else remove it.

    The temporary file is created empty with the permissions a plain open() would give
    (0o666 less the umask), so the renamed file is not left private.
    """
    path = Path(path)
    tmp = path.parent / f".{path.name}.{uuid.uuid4().hex}.tmp"
    os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
