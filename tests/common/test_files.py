"""Atomic writes: the old version or the new one, never half of one, and no temporary left."""

import json

import pytest

from flymimic.common.files import atomic_write, atomic_write_json, copy_folder, replace_folder


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "summary.json"
    atomic_write_json(target, {"v": 1})

    def half(tmp):
        tmp.write_text('{"v": ')
        raise RuntimeError("killed mid-write")

    with pytest.raises(RuntimeError):
        atomic_write(target, half)
    assert json.loads(target.read_text()) == {"v": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]


def test_a_failed_fill_keeps_the_old_folder(tmp_path):
    folder = tmp_path / "best"
    replace_folder(folder, lambda tmp: (tmp / "model").write_text("old"))

    def broken(tmp):
        (tmp / "model").write_text("new")
        raise OSError("disk full")

    with pytest.raises(OSError):
        replace_folder(folder, broken)
    assert (folder / "model").read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["best"]


def test_copy_folder_replaces_the_whole_folder(tmp_path):
    (tmp_path / "src").mkdir()
    (tmp_path / "src" / "a").write_text("A")
    (tmp_path / "dst").mkdir()
    (tmp_path / "dst" / "stale").write_text("S")
    copy_folder(tmp_path / "src", tmp_path / "dst")
    assert sorted(p.name for p in (tmp_path / "dst").iterdir()) == ["a"]
