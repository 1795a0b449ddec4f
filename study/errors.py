"""User-facing errors: one base class, caught once by the CLI and printed as one line."""

from __future__ import annotations

import difflib
import os
import shlex
import shutil
import sys
from collections.abc import Iterable, Mapping
from pathlib import Path


class StudyError(Exception):
    """A mistake in the user's input, reported without a traceback (exit code 2).

    The message names where the problem is (file, line or key), what was expected and what
    was found.
    """

    exit_code = 2


class MapError(StudyError):
    """A map file that cannot be used as a Woods world."""


class ProtocolError(StudyError):
    """A protocol file (TOML) with a missing, unknown or invalid setting."""


class ConfigError(StudyError):
    """A configuration value out of its valid range (raised by the frozen configs)."""


class RunFolderError(StudyError):
    """A run folder that is missing, incomplete or not a run folder."""


def traceback_wanted() -> bool:
    """Whether ``STUDY_TRACEBACK`` asks for the traceback of an operating-system error instead
    of its one-line message (a bug that raises one looks like a missing file otherwise)."""
    return os.environ.get("STUDY_TRACEBACK", "") not in ("", "0")


def study_command() -> str:
    """The ``study`` command as the user can type it again, for the hints in messages.

    ``study`` where the shell finds this one by that name; else the path it was run by
    (``.venv/bin/study`` after the README's install, which puts nothing on PATH), or
    ``PYTHON -m study``. Elsewhere (a script using the library) plain ``study``.
    """
    invoked = sys.argv[0] if sys.argv else ""
    if Path(invoked).name == "study":
        found = shutil.which("study")
        if found and Path(found).resolve() == Path(invoked).resolve():
            return "study"
        return shlex.quote(invoked)
    if Path(invoked).name == "__main__.py" and Path(invoked).parent.name == "study":
        return f"{shlex.quote(sys.executable)} -m study"
    return "study"


def study_hint(*words: object) -> str:
    """A ``study`` command line to print in a hint, each word quoted for the shell where it
    needs it (a run folder with a space in its path)."""
    return " ".join([study_command(), *(shlex.quote(str(word)) for word in words)])


def os_error_text(exc: OSError) -> str:
    """An operating-system error in one line: the path(s), then the system's reason."""
    where = " -> ".join(str(name) for name in (exc.filename, exc.filename2) if name)
    if exc.strerror:
        return f"{where}: {exc.strerror}" if where else exc.strerror
    # (raised by a library with its own words, or none: say what kind of error it was)
    return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


def did_you_mean(word: str, choices: Iterable[str],
                 aliases: Mapping[str, str] | None = None) -> str:
    """Return ``" (did you mean 'x'?)"`` for the closest choice, or ``""`` when none is close.

    ``aliases`` maps other names people use (``mutation``) to a choice (``mu``); a word close to
    an alias suggests the choice it stands for.
    """
    targets = {choice: choice for choice in choices}
    for alias, choice in (aliases or {}).items():
        if choice in targets:
            targets.setdefault(alias, choice)
    close = difflib.get_close_matches(word, list(targets), n=1, cutoff=0.6)
    return f" (did you mean '{targets[close[0]]}'?)" if close else ""
