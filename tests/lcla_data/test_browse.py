"""``lcla-browse``: a dataset logged to an .rrd file that Rerun's own reader opens."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lcla_data.browse import BrowseConfig, browse
from lcla_data.dataset import DatasetError

REPO = Path(__file__).resolve().parents[2]  # subprocesses run the checkout's code

EXPECTED = {
    "/camera/ego",
    "/camera/ego_aug0",
    "/camera/ego_aug3",
    "/map/walls",
    "/map/objects",
    "/map/clutter",
    "/map/obstacle_clusters",
    "/map/goal",
    "/map/success_radius",
    "/map/trajectory",
    "/map/robot",
    "/prompt",
    "/action/left",
    "/action/right",
    "/latent/norm/512",
    "/latent/norm/256",
    "/latent/norm/128",
    "/outcome",
}


def _store(path):
    import rerun.experimental as rrx

    return rrx.RrdReader(path).store()


def test_browse_writes_an_rrd_with_every_panel(tmp_path, shared_dataset):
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
    rrd = browse(
        BrowseConfig(root=shared_dataset, episodes=[0], save=tmp_path / "jpeg.rrd", image_format="jpeg", views="none")
    )
    summary = str(_store(rrd).summary())
    chunks = [x for x in summary.splitlines() if x.startswith("/camera/ego ")]  # Rerun's batcher may cut several
    assert chunks and all("EncodedImage" in x for x in chunks)
    assert sum(int(re.search(r"rows=(\d+)", x).group(1)) for x in chunks) == 20


def test_browse_rejects_an_out_of_range_episode(tmp_path, shared_dataset):
    with pytest.raises(DatasetError, match=r"episode\(s\) \[7\] out of range"):
        browse(BrowseConfig(root=shared_dataset, episodes=[7], save=tmp_path / "x.rrd"))
    assert not (tmp_path / "x.rrd").exists()


def _free_port_pair() -> int:
    """A port p with p and p + 1 free (the web viewer's HTTP and gRPC ports)."""
    for _ in range(50):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port + 1))
            except OSError:
                continue
        return port
    raise RuntimeError("no two adjacent free ports")


def _listening(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


def _descendants(pid: int) -> set[int]:
    """Every live process below ``pid`` (from /proc: its children, theirs, ...)."""
    parents = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] != "Z":
            parents[int(stat.parent.name)] = int(fields[1])
    found, frontier = set(), {pid}
    while frontier:
        frontier = {child for child, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.e2e
@pytest.mark.parametrize("stop", ["SIGTERM", "SIGINT"])
def test_web_serves_without_a_terminal_until_a_signal_then_leaves_nothing_behind(tmp_path, shared_dataset, stop):
    port, temp = _free_port_pair(), tmp_path / "tmp"
    temp.mkdir()
    command = [
        sys.executable,
        "-m",
        "lcla_data.browse",
        f"--root={shared_dataset}",
        "--episodes=[0]",
        "--views=none",
        "--web=true",
        f"--web_port={port}",
    ]
    viewer_cli = subprocess.Popen(
        command,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, "TMPDIR": str(temp)},
        cwd=REPO,
    )
    viewers: set[int] = set()
    try:
        deadline = time.monotonic() + 120
        while not (_listening(port) and _listening(port + 1)):
            assert viewer_cli.poll() is None, viewer_cli.communicate()[0][-3000:]  # no EOFError: it waits on a signal
            assert time.monotonic() < deadline, "the web viewer never listened"
            time.sleep(0.2)
        viewers = _descendants(viewer_cli.pid)
        assert viewers and list(temp.glob("lcla-browse-*/browse.rrd"))  # the viewer serves the temp recording
        viewer_cli.send_signal(getattr(signal, stop))
        log = viewer_cli.communicate(timeout=30)[0]
    finally:
        if viewer_cli.poll() is None:
            viewer_cli.kill()
        left = [pid for pid in viewers if _alive(pid)]
        for pid in left:  # a failing run leaves no viewer behind either
            os.kill(pid, signal.SIGKILL)
    assert viewer_cli.returncode == 0, log[-3000:]
    assert f"{stop}: stopping the web viewer" in log and "Traceback" not in log
    assert not _listening(port) and not _listening(port + 1)
    assert left == []
    assert list(temp.iterdir()) == []
