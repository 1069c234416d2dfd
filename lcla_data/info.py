"""A dataset root's ``meta/info.json``, the file every LeRobot v3.0 dataset starts with, and ``DatasetError``, the
error every lcla dataset reader raises. The lowest layer of ``lcla_data``'s dataset modules: ``integrity``
(pointer checks) and ``dataset`` (``open_dataset``, the readers; it re-exports both names) build on it."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


class DatasetError(ValueError):
    """A dataset root is not a usable lcla/LeRobot dataset; the message names the file and the problem."""


def read_info(root: Path) -> dict[str, Any]:
    """``root/meta/info.json``, checked: a v3.x LeRobot dataset with the fields every lcla reader uses."""
    info_path = Path(root) / "meta" / "info.json"
    if not Path(root).is_dir():
        raise DatasetError(f"{root}: dataset root does not exist or is not a directory")
    if not info_path.is_file():
        raise DatasetError(f"{root}: not a LeRobot dataset (missing {info_path})")
    try:
        info = json.loads(info_path.read_text())
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{info_path}: not valid JSON ({exc})") from exc
    version = info.get("codebase_version")
    if not isinstance(version, str) or not version.startswith("v3"):
        raise DatasetError(f"{info_path}: field 'codebase_version' is {version!r}, expected a v3.x LeRobot dataset")
    for field in ("features", "fps", "data_path", "total_episodes", "total_frames"):
        if field not in info:
            raise DatasetError(f"{info_path}: missing field {field!r}")
    return info
