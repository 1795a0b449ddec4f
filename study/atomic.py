"""Files written whole or not at all (a temporary beside the file, then renamed into place),
and the streams a command's ``--out`` may name instead.

Kept free of heavy imports (no pandas, no pyarrow): the recording layer and the command line
use it as well as the sweep.
"""

from __future__ import annotations

import contextlib
import errno
import os
import stat
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import BinaryIO


def replace_atomically(path: Path, write: Callable[[Path], object], *,
                       make_folder: bool = True) -> None:
    """Make ``path`` with ``write(temporary)``, then rename the temporary into place.

    The file is either complete or absent, and what was at ``path`` is replaced, never written
    into: another name of that file (a hard link) keeps its content. A file replaced keeps its
    permissions where the file system has them. ``make_folder``: make the folder first (the
    sweep's first file to land may be one no session has written beside); a command's ``--out``
    is checked for its folder instead (:func:`out_file`).
    """
    if make_folder:
        path.parent.mkdir(parents=True, exist_ok=True)
    # (the hidden temporary is what a run folder's clean-up removes after a kill; the thread
    # in its name too, so that two writers of one file in one process never share one)
    temporary = path.with_name(f".{path.name}.tmp-{os.getpid()}-{threading.get_ident()}")
    try:
        write(temporary)
        # (best effort: a file system without Unix modes, vfat say, may refuse the chmod)
        with contextlib.suppress(OSError):
            os.chmod(temporary, stat.S_IMODE(path.stat().st_mode) & 0o777)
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


def _standard_output(path: Path) -> int | None:
    """1 or 2 when ``path`` is the file this process's stdout or stderr writes to (``--out
    /dev/stdout`` with the output sent to a file), else None."""
    try:
        found = os.stat(path)
    except OSError:
        return None
    for descriptor in (1, 2):
        with contextlib.suppress(OSError, ValueError):
            if os.path.samestat(found, os.fstat(descriptor)):
                return descriptor
    return None


def is_stream(path: Path) -> bool:
    """Whether ``path`` is something written through rather than a file to replace: a device
    or a pipe (``/dev/stdout``, a named pipe), or the file this process's standard output or
    error goes to (a shell's ``> file`` or ``>> file`` behind ``/dev/stdout``)."""
    if not path.exists() or path.is_dir():
        return False
    return not path.is_file() or _standard_output(path) is not None


@contextlib.contextmanager
def opened_stream(path: Path) -> Iterator[BinaryIO]:
    """``path`` (:func:`is_stream`) open to write through, in bytes.

    This process's own stdout or stderr is written through its Python stream, flushed first
    and after, not opened again: opening the file behind it anew would truncate it (a ``>>``
    file's earlier content too) and put what is printed and what is written out of order.
    """
    descriptor = _standard_output(path)
    if descriptor is None:
        with open(path, "wb") as stream:
            yield stream
        return
    text = sys.stdout if descriptor == 1 else sys.stderr
    text.flush()
    yield text.buffer
    text.buffer.flush()


def write_out(target: Path, write: Callable[[BinaryIO], object]) -> None:
    """Write a command's ``--out`` (``target`` from :func:`out_file`) with ``write(file)``, in
    bytes: through the stream it is, or as a new file renamed into place - so that another
    name of the file that was there (a hard link to a recording) keeps its content, and a
    write cut short leaves no half file."""
    if is_stream(target):
        with opened_stream(target) as stream:
            write(stream)
        return

    def to_file(temporary: Path) -> None:
        with open(temporary, "wb") as file:
            write(file)

    replace_atomically(target, to_file, make_folder=False)


def out_file(path: Path) -> Path:
    """Where a command's ``--out`` file is to be written: the file a link points at (the link
    stays), or the stream itself; a ``ValueError`` that says why when that is no file in an
    existing folder. Checked before the command does its work, not after."""
    if is_stream(path):
        return path
    if path.is_dir():
        raise ValueError("expected a file to write, found a folder")
    try:
        os.stat(path)
    except OSError as exc:
        # (a loop is said here: Python 3.13's resolve() no longer raises on one)
        if exc.errno == errno.ELOOP:
            raise ValueError("expected a file to write, found a loop of links") from None
    try:
        target = path.resolve(strict=False)
    except RuntimeError:  # (a loop, as Python 3.11-3.12 say it)
        raise ValueError("expected a file to write, found a loop of links") from None
    except OSError as exc:  # (a link that cannot be read, say)
        raise ValueError(f"expected a file to write, found a path that does not resolve "
                         f"({exc.strerror or exc})") from None
    if not target.parent.is_dir():
        where = f" (where the link {path} points)" if path.is_symlink() else ""
        raise ValueError(f"expected an existing folder to write into, found no "
                         f"{target.parent}{where}")
    return target
