"""Atomic file writes for the library's opt-in outputs (sweep files, optimiser checkpoints)."""

import os
import tempfile


def atomic_write(path, write):
    """Call `write(tmp)` on a temporary file beside `path`, then rename it to `path`: a job
    killed at any moment leaves either the previous file or the new one, never half of one."""
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{os.path.basename(path)}.",
                               suffix=".tmp")
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
