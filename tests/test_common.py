"""Atomic output files: a failed write never replaces or corrupts an existing file."""

import json

import pytest

from porosurrogate.commands.common import atomic_write, write_json


def test_failed_write_leaves_existing_file_and_no_temporary(tmp_path):
    target = tmp_path / "result.json"
    write_json(str(target), {"a": 1})

    def broken(tmp):
        with open(tmp, "w") as fh:
            fh.write('{"a": ')  # partial
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        atomic_write(str(target), broken)
    assert json.loads(target.read_text()) == {"a": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["result.json"]


def test_json_to_stdout(capsys):
    write_json("-", {"x": [1.5]})
    assert json.loads(capsys.readouterr().out) == {"x": [1.5]}


def test_json_to_a_pipe_writes_through_it_and_keeps_it_a_pipe(tmp_path):
    """A device or pipe target (``--json /dev/null``) is written in place: renaming a temporary
    file onto it would replace /dev/null with a regular file (it did, on the project's machines)."""
    import os
    import stat
    import threading

    fifo = tmp_path / "out.fifo"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(open(fifo).read()), daemon=True)
    reader.start()
    write_json(str(fifo), {"a": 2})
    reader.join(timeout=10)
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    assert json.loads(got[0]) == {"a": 2}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.fifo"]


def test_json_is_strict_non_finite_values_are_null(capsys):
    import numpy as np

    write_json("-", {"failed": float("nan"), "errors": np.array([0.5, np.inf]), "n": np.int64(3),
                     "nested": {"x": (-np.inf, np.float32(2.0))}})
    text = capsys.readouterr().out
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {"failed": None, "errors": [0.5, None], "n": 3, "nested": {"x": [None, 2.0]}}
