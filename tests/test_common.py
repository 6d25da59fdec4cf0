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
