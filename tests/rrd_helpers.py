"""Reading back what lcla writes to Rerun, with Rerun's own reader (``rerun.experimental.RrdReader``)."""

from __future__ import annotations

from pathlib import Path


def blueprint_views(path: str | Path) -> dict[str, tuple[str, str]]:
    """The blueprint sent with the ``.rrd`` at ``path``: view name -> (view class, space origin); {} if none."""
    import rerun.experimental as rrx

    reader = rrx.RrdReader(str(path))
    views: dict[str, tuple[str, str]] = {}
    for entry in reader.blueprints():
        for chunk in reader.store(store=entry).stream().to_chunks():
            if not str(chunk.entity_path).startswith("/view/") or str(chunk.entity_path).endswith("ViewContents"):
                continue
            row = chunk.to_record_batch().to_pydict()
            if "ViewBlueprint:display_name" in row:
                views[row["ViewBlueprint:display_name"][0][0]] = (
                    row["ViewBlueprint:class_identifier"][0][0],
                    row["ViewBlueprint:space_origin"][0][0],
                )
    return views
