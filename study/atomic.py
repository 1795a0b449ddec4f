"""Files written whole or not at all: a temporary beside the file, then renamed into place.

Kept free of heavy imports (no pandas, no pyarrow): the recording layer and the command line
use it as well as the sweep.
"""

from __future__ import annotations

import os
import stat
from collections.abc import Callable
from pathlib import Path


def replace_atomically(path: Path, write: Callable[[Path], object], *,
                       make_folder: bool = True) -> None:
    """Make ``path`` with ``write(temporary)``, then rename the temporary into place.

    The file is either complete or absent, and what was at ``path`` is replaced, never written
    into: another name of that file (a hard link) keeps its content. A file replaced keeps its
    permissions. ``make_folder``: make the folder first (the sweep's first file to land may be
    one no session has written beside); a command's ``--out`` is checked for its folder instead.
    """
    if make_folder:
        path.parent.mkdir(parents=True, exist_ok=True)
    # (the hidden temporary is what a run folder's clean-up removes after a kill)
    temporary = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        write(temporary)
        try:
            os.chmod(temporary, stat.S_IMODE(path.stat().st_mode))
        except FileNotFoundError:
            pass  # (a new file: the default permissions)
        os.replace(temporary, path)
    except BaseException as error:
        temporary.unlink(missing_ok=True)
        if isinstance(error, OSError) and error.filename == str(temporary):
            # (the file asked for is what the reader knows of, not its hidden temporary)
            raise OSError(error.errno, error.strerror, str(path)) from error
        raise


def write_bytes_atomic(path: Path, content: bytes) -> None:
    """Write a file's bytes so that it is either complete or absent (see
    :func:`replace_atomically`)."""
    replace_atomically(path, lambda temporary: temporary.write_bytes(content))


def is_stream(path: Path) -> bool:
    """Whether ``path`` is something written through rather than a file: a device or a pipe
    (``/dev/stdout``, a named pipe)."""
    return path.exists() and not path.is_file() and not path.is_dir()


def out_file(path: Path) -> Path:
    """Where a command's ``--out`` file is to be written: the file a link points at (the link
    stays), or the stream itself; a ``ValueError`` that says why when that is no file in an
    existing folder. Checked before the command does its work, not after."""
    if is_stream(path):
        return path
    if path.is_dir():
        raise ValueError("expected a file to write, found a folder")
    try:
        target = path.resolve(strict=False)
    except RuntimeError:  # (Python 3.11-3.12 say a loop so)
        raise ValueError("expected a file to write, found a loop of links") from None
    except OSError as exc:  # (3.13 and later: ELOOP)
        raise ValueError(f"expected a file to write, found a link that leads nowhere ({exc})"
                         ) from None
    if not target.parent.is_dir():
        where = f" (where the link {path} points)" if target != path.absolute() else ""
        raise ValueError(f"expected an existing folder to write into, found no "
                         f"{target.parent}{where}")
    return target
