"""``lcla-browse``: a dataset logged to an .rrd file that Rerun's own reader opens."""

from __future__ import annotations

import re

import pytest

from lcla_data.browse import BrowseConfig

EXPECTED = {
    "/camera/ego", "/camera/ego_aug0", "/camera/ego_aug3", "/map/walls", "/map/objects", "/map/clutter",
    "/map/obstacle_clusters", "/map/goal", "/map/success_radius", "/map/trajectory", "/map/robot", "/prompt",
    "/action/left", "/action/right", "/latent/norm/512", "/latent/norm/256", "/latent/norm/128", "/outcome",
}


def _store(path):
    import rerun.experimental as rrx

    return rrx.RrdReader(path).store()


def test_browse_writes_an_rrd_with_every_panel(tmp_path, shared_dataset):
    from lcla_data.browse import browse

    rrd = browse(BrowseConfig(root=shared_dataset, episodes=[1, 2], save=tmp_path / "two.rrd"))
    store = _store(rrd)
    paths = set(store.schema().entity_paths())
    assert EXPECTED <= paths
    assert {"/videos/ego/episode_000001", "/videos/ego/episode_000002"} <= paths
    summary = str(store.summary())
    lines = [x for x in summary.splitlines() if x.startswith("/action/left ")]
    assert sum(int(x.split("rows=")[1].split()[0]) for x in lines) == 40  # 2 episodes x 20 frames
    assert all("'frame'" in x and "'time'" in x for x in lines)  # both timelines
    from rrd_helpers import blueprint_views

    views = blueprint_views(rrd)  # the layout sent with the recording: camera large, views beside it, map large
    assert views["camera ego"] == ("2D", "camera/ego") and views["map"] == ("2D", "map")
    assert {f"ego_aug{v}" for v in range(4)} <= set(views) and views["actions"] == ("TimeSeries", "action")
    assert views["latent norms"] == ("TimeSeries", "latent")
    assert views["prompt"][0] == "TextDocument" and views["outcome"][0] == "TextLog"


def test_browse_jpeg_mode_logs_images(tmp_path, shared_dataset):
    from lcla_data.browse import browse

    rrd = browse(BrowseConfig(root=shared_dataset, episodes=[0], save=tmp_path / "jpeg.rrd", image_format="jpeg",
                              views="none"))
    summary = str(_store(rrd).summary())
    chunks = [x for x in summary.splitlines() if x.startswith("/camera/ego ")]  # Rerun's batcher may cut several
    assert chunks and all("EncodedImage" in x for x in chunks)
    assert sum(int(re.search(r"rows=(\d+)", x).group(1)) for x in chunks) == 20


def test_browse_rejects_an_out_of_range_episode(tmp_path, shared_dataset):
    from lcla_data.browse import browse
    from lcla_data.dataset import DatasetError

    with pytest.raises(DatasetError, match=r"episode\(s\) \[7\] out of range"):
        browse(BrowseConfig(root=shared_dataset, episodes=[7], save=tmp_path / "x.rrd"))
    assert not (tmp_path / "x.rrd").exists()
