"""What a user's input file is, for the messages of the readers (path, robot, axis and trajectory
files): every reader accepts a regular file only (a FIFO would block, /dev/zero never ends)."""
from __future__ import annotations

import os
import stat
from pathlib import Path

_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
          (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


def file_problem(path: str | Path, what: str) -> str | None:
    """None when ``path`` is (or links to) a regular file; else the message naming what it is
    and what is allowed: "x: no such path file", "x: is a FIFO (named pipe), not a regular file; ...",
    "x: is a symbolic link to /dev/zero, a character device; ..."."""
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        if os.path.islink(p):
            return f"{p}: is a symbolic link to {os.readlink(p)}, which does not exist; give a {what} (a regular file)"
        return f"{p}: no such {what}"
    except OSError as e:
        return f"{p}: cannot read the {what}: {e.strerror or e}"
    if stat.S_ISREG(st.st_mode):
        return None
    kind = next((name for test, name in _KINDS if test(st.st_mode)), "not a regular file")
    link = f"is a symbolic link to {os.path.realpath(p)}, {kind}" if os.path.islink(p) else f"is {kind}"
    return f"{p}: {link}, not a regular file; give the {what} as a regular file"
