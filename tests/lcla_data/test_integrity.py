"""``lcla-dataset check|repair``: every ``meta/episodes`` pointer of a recording resolves; a broken one is
named in one line and repaired in place, atomically."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from lcla_data.dataset import DatasetError
from lcla_data.integrity import check_pointers, episodes_files, pointer_problems, repair_pointers


def _set_column(path: Path, column: str, values: list) -> None:
    table = pq.read_table(path)
    i = table.schema.get_field_index(column)
    pq.write_table(table.set_column(i, table.schema.field(i), pa.array(values, table.schema.field(i).type)), path)


@pytest.fixture
def copy(shared_dataset, tmp_path) -> Path:
    return Path(shutil.copytree(shared_dataset, tmp_path / "copy"))


def _with_lerobots_merge_defect(root: Path) -> Path:
    """What ``aggregate_datasets`` wrote before ``merge_shards`` repaired it: file_index = episode index."""
    path = episodes_files(root)[0][0]
    _set_column(path, "meta/episodes/file_index", pq.read_table(path).column("episode_index").to_pylist())
    return path


def test_a_fresh_recording_has_one_episodes_file_and_every_pointer_resolves(shared_dataset):
    root = shared_dataset
    assert [(c, f) for _, c, f in episodes_files(root)] == [(0, 0)]
    assert pointer_problems(root) == []
    # the one shard was moved into place: its data files stay one per episode, pointed at by each row
    assert pq.read_table(episodes_files(root)[0][0]).column("data/file_index").to_pylist() == [0, 1, 2]
    assert len(list((root / "data").rglob("*.parquet"))) == 3


def test_check_names_the_file_column_found_and_expected_value(copy):
    path = _with_lerobots_merge_defect(copy)
    with pytest.raises(DatasetError) as err:
        check_pointers(copy)
    message = str(err.value)
    assert "\n" not in message
    assert str(path) in message and "meta/episodes/file_index" in message
    assert "are [0, 1], expected [0, 0]" in message and "lcla-dataset repair" in message


def test_repair_rewrites_only_the_pointer_columns(copy):
    path = _with_lerobots_merge_defect(copy)
    before = pq.read_table(path)
    assert repair_pointers(copy) == 1
    after = pq.read_table(path)
    assert pointer_problems(copy) == []
    assert after.schema == before.schema and after.column("meta/episodes/file_index").to_pylist() == [0, 0, 0]
    assert all(after.column(c) == before.column(c) for c in before.column_names if c != "meta/episodes/file_index")
    assert repair_pointers(copy) == 0  # already right: nothing rewritten
    assert not list(copy.rglob("*.repair-tmp"))


def test_repair_restores_wrong_data_pointers_from_the_data_files(copy):
    path = episodes_files(copy)[0][0]
    _set_column(path, "data/file_index", [0, 3, 7])
    assert any("data/file_index" in p and "does not exist" in p for p in pointer_problems(copy))
    repair_pointers(copy)
    assert pq.read_table(path).column("data/file_index").to_pylist() == [0, 1, 2]  # one data file per episode


def test_a_failed_repair_leaves_the_original_untouched(copy, monkeypatch):
    import os

    path = _with_lerobots_merge_defect(copy)
    original = path.read_bytes()

    def disk_full(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", disk_full)
    with pytest.raises(OSError, match="No space left"):
        repair_pointers(copy)
    assert path.read_bytes() == original
    assert not list(copy.rglob("*.repair-tmp"))


def test_check_finds_inconsistent_frame_ranges(copy):
    _set_column(episodes_files(copy)[0][0], "dataset_to_index", [20, 41, 60])
    problems = pointer_problems(copy)
    assert any("episode 1" in p and "20..41 with length 20, expected 20..40" in p for p in problems)
    assert any("episode 1" in p and "holds (rows, first index, last index) = (20, 20, 39)" in p for p in problems)
    assert not any("episode 2" in p for p in problems)


def test_check_finds_a_missing_video_file(copy):
    video = next((copy / "videos").rglob("*.mp4"))
    video.unlink()
    assert any(str(video) in p and "does not exist" in p for p in pointer_problems(copy))


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "lcla_data.dataset_cli", *args],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=Path(__file__).resolve().parents[2],
    )


@pytest.mark.slow
@pytest.mark.e2e
def test_cli_check_fails_in_one_line_and_repair_fixes(copy):
    _with_lerobots_merge_defect(copy)
    out = _cli("check", "--root", str(copy))
    assert out.returncode == 1
    assert out.stderr.strip().startswith("lcla-dataset: error: ") and len(out.stderr.strip().splitlines()) == 1
    assert _cli("repair", "--root", str(copy)).returncode == 0
    out = _cli("check", "--root", str(copy))
    assert out.returncode == 0 and "every meta/episodes pointer resolves (3 episodes, 60 frames)" in out.stderr


def test_cli_rejects_an_unknown_command_and_a_missing_root(tmp_path):
    out = _cli("fix", "--root", str(tmp_path))
    assert out.returncode == 1 and "expected a command, one of ['check', 'repair'], found 'fix'" in out.stderr
    out = _cli("check", "--root", str(tmp_path / "nope"))
    assert out.returncode == 1 and "does not exist" in out.stderr
    assert "usage: lcla-dataset" in _cli("--help").stdout
