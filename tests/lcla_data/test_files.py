"""``lcla_data.files.read_json``: the one JSON reader; a missing or broken file is one line naming it."""

from __future__ import annotations

import re

import pytest

from lcla_data.dataset import DatasetError, read_info, read_meta
from lcla_data.files import read_json


def test_read_json_returns_the_parsed_file(tmp_path):
    (tmp_path / "a.json").write_text('{"x": [1, 2]}')
    assert read_json(tmp_path / "a.json", "thing") == {"x": [1, 2]}


def test_a_missing_file_names_the_path_and_what_was_expected(tmp_path):
    path = re.escape(str(tmp_path / "a.json"))
    with pytest.raises(FileNotFoundError, match=rf"^{path}: missing; expected the thing$"):
        read_json(tmp_path / "a.json", "thing")


def test_a_broken_file_raises_the_callers_error_class_naming_the_file(tmp_path):
    (tmp_path / "a.json").write_text('{"x": ')
    with pytest.raises(
        DatasetError,
        match=rf"^{re.escape(str(tmp_path / 'a.json'))}: not valid JSON \(.*\); "
        "expected the thing$",
    ):
        read_json(tmp_path / "a.json", "thing", DatasetError)


def test_the_dataset_readers_refuse_a_broken_meta_file_in_one_line(tmp_path):
    (tmp_path / "meta").mkdir()
    (tmp_path / "meta" / "info.json").write_text("{")
    (tmp_path / "meta" / "lcla_room.json").write_bytes(b"\xff")  # not UTF-8 either
    with pytest.raises(DatasetError, match=rf"^{re.escape(str(tmp_path / 'meta' / 'info.json'))}: not valid JSON"):
        read_info(tmp_path)
    with pytest.raises(DatasetError, match=rf"^{re.escape(str(tmp_path / 'meta' / 'lcla_room.json'))}: not valid"):
        read_meta(tmp_path, "meta/lcla_room.json")
