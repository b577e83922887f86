"""Why a path given on the command line or in a scenario is not a file to read, in words."""

from __future__ import annotations

import errno
import os
from pathlib import Path


def why_missing(path: str | Path) -> str | None:
    """None where ``path`` exists; else what is wrong with it, to follow "X is ...": a symbolic
    link in a loop, or to a target that is not there, reads as "not found" to ``Path.exists``
    (it swallows ELOOP and ENOENT alike), and the user then looks for a file that is there."""
    p = os.fspath(path)
    try:
        os.stat(p)
        return None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            return "a symbolic link in a loop (it leads back to itself): point it at the file"
        if os.path.islink(p):
            return f"a symbolic link to {os.readlink(p)}, which does not exist"
        return "not found"
    except ValueError:  # an embedded NUL byte
        return "not a path (it holds a NUL byte)"
