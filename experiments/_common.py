"""Small helpers shared by the experiment scripts (not part of the library)."""

import os
import tempfile


def atomic_write(path, data, mode="w"):
    """Write `data` to `path` through a temporary file and a rename: an interrupted run never
    leaves a half-written result."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode) as fh:
            fh.write(data)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
