"""Writing output files atomically: nothing half-written is ever at the target path.

A writer writes a temporary file in the target's directory, which is then renamed onto the
target (``os.replace``, atomic on POSIX). The file gets the permissions an ordinary ``open``
would give (0666 minus the umask), not ``mkstemp``'s 0600; the temporary file is removed if
writing fails.
"""

import os
import tempfile
from pathlib import Path
from typing import Callable, Union

PathLike = Union[str, os.PathLike]


def atomic_output(path: PathLike, write: Callable[[str], None]) -> Path:
    """``write(tmp_path)`` then rename ``tmp_path`` onto ``path``; returns ``path``."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix='.' + path.name + '.', suffix='.tmp', dir=str(path.parent))
    os.close(fd)
    try:
        write(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def atomic_write_text(path: PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically."""
    def write(tmp: str) -> None:
        with open(tmp, 'w') as fh:
            fh.write(text)
    return atomic_output(path, write)


def exclusive_lock(path: PathLike):
    """An open handle on ``path`` holding an exclusive ``flock`` (kept while the handle is open, and
    released when the process ends), or None if another process holds it; OSError if the file
    cannot be opened. The file's content is never written."""
    import fcntl
    fh = open(path, 'a')
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        fh.close()
        return None
    return fh
