"""The atomic file writes every writer of the project goes through."""

import os

import pytest

from swingup._util.files import atomic_open, atomic_write_bytes, atomic_write_text, current_umask
from swingup.errors import OutputError


def test_the_umask_is_read_without_being_changed_and_gives_the_mode_of_a_plain_open(tmp_path):
    old = os.umask(0o027)
    try:
        assert current_umask() == 0o027
        assert os.umask(0o027) == 0o027  # still what it was
        atomic_write_text(tmp_path / "a.txt", "x")
        with open(tmp_path / "plain.txt", "w") as fh:
            fh.write("x")
        assert os.stat(tmp_path / "a.txt").st_mode & 0o777 == os.stat(tmp_path / "plain.txt").st_mode & 0o777 == 0o640
    finally:
        os.umask(old)


def test_a_write_that_fails_half_way_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "design.csv"
    atomic_write_text(target, "old contents\n")
    with pytest.raises(RuntimeError, match="killed"), atomic_open(target) as fh:
        fh.write("new, half")
        raise RuntimeError("killed")
    assert target.read_text() == "old contents\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["design.csv"]


def test_explicit_permissions_and_binary_contents(tmp_path):
    atomic_write_bytes(tmp_path / "k.bin", b"\x00\x01", perms=0o600)
    assert (tmp_path / "k.bin").read_bytes() == b"\x00\x01"
    assert os.stat(tmp_path / "k.bin").st_mode & 0o777 == 0o600


def test_a_folder_that_does_not_exist_is_an_output_error(tmp_path):
    with pytest.raises(OutputError, match="cannot write into"):
        atomic_write_text(tmp_path / "missing" / "a.txt", "x")
