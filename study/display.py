"""Whether this machine can show a window: the Rerun viewer and live sessions need one."""

from __future__ import annotations

import os
import sys


def missing_display() -> str | None:
    """Why no window can be shown here, or None when one can (or it cannot be told).

    Only X11 and Wayland systems are checked: there a program without ``DISPLAY`` or
    ``WAYLAND_DISPLAY`` cannot open a window - the Rerun viewer dies at once, and SDL falls back
    to an off-screen driver that nobody sees.
    """
    if not sys.platform.startswith(("linux", "freebsd", "openbsd", "netbsd")):
        return None
    if any(os.environ.get(name) for name in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET")):
        return None
    return "no display here (DISPLAY and WAYLAND_DISPLAY are unset)"
