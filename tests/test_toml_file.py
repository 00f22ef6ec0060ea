"""A user's TOML file (robot description, axis): every way the file itself can be unusable gives
the caller's input error naming the file and, where known, the line; a byte-order mark is fine."""
from __future__ import annotations

import pytest

from dynamics.axis import AxisSpecError, load_axis
from dynamics.description import RobotDescriptionError, load_robot
from dynamics.toml_file import read_toml_file


def test_a_valid_file_with_a_byte_order_mark(tmp_path):
    p = tmp_path / "a.toml"
    p.write_bytes("\ufeff# comment\n[x]\nvalue = 1.5\n".encode())
    data, text = read_toml_file(p)
    assert data == {"x": {"value": 1.5}} and text.startswith("# comment")


@pytest.mark.parametrize("content, line, words", [
    (b"a = 1\nb = 2\nc = \xff\n", 3, "not UTF-8 text (byte 0xff)"),
    (b"a = 1\n\n[x\n", 3, "not valid TOML"),
    (b"a = 1\na = 2\n", 2, "not valid TOML"),
])
@pytest.mark.parametrize("loader, error", [(load_axis, AxisSpecError), (load_robot, RobotDescriptionError)])
def test_bad_files_name_the_file_and_line(tmp_path, content, line, words, loader, error):
    p = tmp_path / "bad.toml"
    p.write_bytes(content)
    with pytest.raises(error) as ei:
        loader(p)
    assert str(p) in str(ei.value) and words in str(ei.value)
    assert ei.value.line == line and ei.value.source == str(p)


@pytest.mark.parametrize("loader, error", [(load_axis, AxisSpecError), (load_robot, RobotDescriptionError)])
def test_a_directory_or_a_missing_file(tmp_path, loader, error):
    with pytest.raises(error, match="is a directory"):
        loader(tmp_path)
    with pytest.raises(error, match="no such"):
        loader(tmp_path / "missing.toml")
