"""Bad input: every error names the file and what is wrong, and nothing already written changes."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import pytest

from lcla_data import schema
from lcla_data.dataset import DatasetError, open_dataset


def _digest(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.fixture
def copy(tmp_path, shared_dataset) -> Path:
    dst = tmp_path / "copy"
    shutil.copytree(shared_dataset, dst)
    return dst


def test_a_root_that_is_not_a_lerobot_dataset(tmp_path):
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(DatasetError, match=r"not a LeRobot dataset \(missing .*meta/info.json\)"):
        open_dataset(tmp_path)
    with pytest.raises(DatasetError, match="does not exist"):
        open_dataset(tmp_path / "nowhere")
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]  # no Hub download landed here


def test_a_missing_feature_is_named(copy):
    info_path = copy / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    del info["features"][schema.latent_key(128)]
    info_path.write_text(json.dumps(info))
    before = _digest(copy)
    with pytest.raises(DatasetError, match=r"info.json: missing feature\(s\) \['expert.latent_128'\]"):
        open_dataset(copy, require=schema.REQUIRED_FEATURES)
    from lcla_data.browse import BrowseConfig, browse

    with pytest.raises(DatasetError, match="expert.latent_128"):
        browse(BrowseConfig(root=copy, save=copy.parent / "x.rrd"))
    assert _digest(copy) == before


def test_a_latent_width_mismatch_is_named(copy):
    info_path = copy / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info["features"][schema.latent_key(256)]["shape"] = [64]
    info_path.write_text(json.dumps(info))
    with pytest.raises(DatasetError, match=r"'expert.latent_256' has shape \[64\], expected \[256\]"):
        open_dataset(copy, latent_dims=(512, 256, 128))


def test_a_corrupt_parquet_file_is_named(copy):
    data = sorted((copy / "data").rglob("*.parquet"))[0]
    data.write_bytes(data.read_bytes()[: len(data.read_bytes()) // 2])
    before = _digest(copy)
    with pytest.raises(DatasetError, match=rf"{data}: not a readable parquet file"):
        open_dataset(copy)
    from lcla_data.augment import AugmentConfig, augment_dataset

    with pytest.raises(DatasetError, match="not a readable parquet file"):
        augment_dataset(AugmentConfig(src=copy, dst=copy.parent / "aug", progress=False))
    assert not (copy.parent / "aug").exists() and not (copy.parent / "aug.partial").exists()
    assert _digest(copy) == before


def test_a_truncated_video_file_is_named(copy):
    video = sorted((copy / "videos").rglob("*.mp4"))[0]
    video.write_bytes(video.read_bytes()[: len(video.read_bytes()) * 2 // 3])
    with pytest.raises(DatasetError, match=rf"{video}: "):
        open_dataset(copy)
