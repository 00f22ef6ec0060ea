"""Reading a user's TOML file (a robot description, an axis): one place that turns what can go
wrong with the file itself -- a directory, a missing file, text that is not UTF-8, invalid TOML --
into the caller's input error, naming the file and, where known, the line."""
from __future__ import annotations

import re
import tomllib
from pathlib import Path

from dynamics.errors import InputError
from dynamics.user_files import file_problem

_TOML_LINE = re.compile(r"\(at line (\d+), column \d+\)")


def read_toml_file(path: str | Path, error: type[InputError] = InputError,
                   what: str = "file") -> tuple[dict, str]:
    """(data, text) of the TOML file at ``path`` (UTF-8, a byte-order mark allowed).

    Raises ``error`` (an InputError subclass, with ``source`` the path and ``line`` where known)
    when ``path`` is a directory, does not exist, is not UTF-8 text or is not valid TOML; ``what``
    names the kind of file in the messages ("robot description", "axis file").
    """
    path = Path(path)
    source = str(path)
    problem = file_problem(path, f"TOML {what}")
    if problem is not None:
        raise error(problem, source=source)
    data = path.read_bytes()
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        line = data[:e.start].count(b"\n") + 1
        raise error(f"{source} line {line}: not UTF-8 text (byte 0x{data[e.start]:02x}); save the {what} as "
                    "UTF-8", source=source, line=line) from None
    return parse_toml(text, source, error), text


def parse_toml(text: str, source: str, error: type[InputError] = InputError) -> dict:
    """The TOML document ``text`` read from ``source``; ``error`` (with the line) if it is invalid."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        m = _TOML_LINE.search(str(err))
        raise error(f"{source}: not valid TOML: {err}", source=source,
                    line=int(m.group(1)) if m else None) from None
