from __future__ import annotations

import stat
from pathlib import Path

import pytest

from robots.fileio import atomic_path, write_bytes_atomic, write_text_atomic


def test_writes_replace_whole_files(tmp_path: Path) -> None:
    p = tmp_path / "sub" / "a.bin"
    write_bytes_atomic(p, b"one")
    write_bytes_atomic(p, b"two")
    assert p.read_bytes() == b"two"
    assert stat.S_IMODE(p.stat().st_mode) == 0o644
    write_text_atomic(tmp_path / "t.txt", "hello")
    assert (tmp_path / "t.txt").read_text() == "hello"


def test_failure_mid_write_keeps_the_old_file_and_no_temporary(tmp_path: Path) -> None:
    p = tmp_path / "keep.json"
    write_text_atomic(p, "old")
    with pytest.raises(RuntimeError), atomic_path(p) as tmp:
        tmp.write_text("half")
        raise RuntimeError("crash while writing")
    assert p.read_text() == "old"
    assert sorted(f.name for f in tmp_path.iterdir()) == ["keep.json"]
