"""Atomic result files: readable like any new file, no temporary left behind."""

from __future__ import annotations

import json
import os
import stat

import pytest

from merge_eval.io import write_json_atomic


def test_json_is_written_with_the_umask_mode_and_no_temp_file(tmp_path):
    old = os.umask(0o022)
    try:
        path = write_json_atomic(tmp_path / "out" / "r.json", {"x": float("inf"), "y": [1.5]})
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644
    assert json.loads(path.read_text()) == {"x": None, "y": [1.5]}
    assert [p.name for p in path.parent.iterdir()] == ["r.json"]


def test_atomic_output_leaves_nothing_when_the_writer_fails(tmp_path) -> None:
    from merge_eval.io import atomic_output

    target = tmp_path / "fig.png"
    with pytest.raises(KeyboardInterrupt), atomic_output(target) as tmp:
        assert tmp.suffix == ".png" and tmp.parent == tmp_path
        tmp.write_bytes(b"half")
        raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []
    with atomic_output(target) as tmp:
        tmp.write_bytes(b"whole")
    assert target.read_bytes() == b"whole" and list(tmp_path.iterdir()) == [target]
