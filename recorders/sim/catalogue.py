"""The object catalogue of procedural rooms: household categories with part templates and colour palettes.

The catalogue is data, ``catalogue.toml`` next to this module (its header documents the format). Parts
are read by the room-spec parser (``room_spec._Parser.part``), so a template is exactly what a room spec
writes; every error names the file and the field, what was found and what was expected.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

from .room_spec import Part, RoomSpecError, _Parser

CATALOGUE_PATH = Path(__file__).parent / "catalogue.toml"
PLACEMENTS = ("wall", "flush", "free")  # back against a wall (small gap), touching it, or anywhere


@dataclass(frozen=True)
class Category:
    name: str  # the prompt's noun ("washing_machine" -> "washing machine")
    placement: str  # one of PLACEMENTS; clutter is always "free"
    colors: tuple[str, ...]  # palette: names from Catalogue.colors
    templates: tuple[tuple[Part, ...], ...]  # alternative shapes, each a list of parts (object frame, +y = back)


@dataclass(frozen=True)
class Catalogue:
    colors: dict[str, tuple[float, float, float]]
    categories: tuple[Category, ...]
    clutter: tuple[Category, ...]
    size_jitter: float  # relative, per axis per object
    color_jitter: float  # absolute, per channel
    source: str


def load_catalogue(path: str | Path = CATALOGUE_PATH) -> Catalogue:
    path = Path(path)
    if not path.exists():
        raise RoomSpecError(f"{path}: catalogue file does not exist")
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise RoomSpecError(f"{path}: not valid TOML: {exc}") from exc
    p = _Parser(str(path))
    colors_raw = p.get(raw, "colors", "")
    if not isinstance(colors_raw, dict) or not colors_raw:
        raise p.fail("colors", f"expected a table of colour names to [r, g, b], found {colors_raw!r}")
    colors = {name: p.color(value, f"colors.{name}")[:3] for name, value in colors_raw.items()}
    size_jitter = p.number(raw.get("size_jitter", 0.15), "size_jitter", nonneg=True)
    if size_jitter >= 1:
        raise p.fail("size_jitter", f"expected a relative jitter in [0, 1), found {size_jitter}")
    color_jitter = p.number(raw.get("color_jitter", 0.04), "color_jitter", nonneg=True)

    def category(item, where: str, *, clutter: bool) -> Category:
        if not isinstance(item, dict):
            raise p.fail(where, f"expected a table, found {item!r}")
        name = p.string(p.get(item, "name", where), f"{where}.name")
        placement = "free" if clutter else p.get(item, "placement", where)
        if placement not in PLACEMENTS:
            raise p.fail(f"{where}.placement", f"expected one of {list(PLACEMENTS)}, found {placement!r}")
        palette = p.get(item, "colors", where)
        if not isinstance(palette, list) or not palette:
            raise p.fail(f"{where}.colors", f"expected a non-empty list of colour names, found {palette!r}")
        for i, c in enumerate(palette):
            if c not in colors:
                raise p.fail(f"{where}.colors[{i}]", f"unknown colour {c!r}; expected one of {sorted(colors)}")
        templates = p.get(item, "templates", where)
        if not isinstance(templates, list) or not templates:
            raise p.fail(f"{where}.templates", f"expected a non-empty list of part lists, found {templates!r}")
        parsed = []
        for i, parts in enumerate(templates):
            if not isinstance(parts, list) or not parts:
                raise p.fail(f"{where}.templates[{i}]", f"expected a non-empty list of parts, found {parts!r}")
            parsed.append(tuple(p.part(part, f"{where}.templates[{i}][{j}]") for j, part in enumerate(parts)))
        return Category(name=name, placement=placement, colors=tuple(palette), templates=tuple(parsed))

    def many(key: str, *, clutter: bool) -> tuple[Category, ...]:
        items = p.get(raw, key, "")
        if not isinstance(items, list) or not items:
            raise p.fail(key, f"expected a non-empty array of tables [[{key}]], found {items!r}")
        out = tuple(category(item, f"{key}[{i}]", clutter=clutter) for i, item in enumerate(items))
        seen: dict[str, int] = {}
        for i, c in enumerate(out):
            if c.name in seen:
                raise p.fail(f"{key}[{i}].name", f"duplicate name {c.name!r} (also at {key}[{seen[c.name]}])")
            seen[c.name] = i
        return out

    return Catalogue(
        colors=colors,
        categories=many("categories", clutter=False),
        clutter=many("clutter", clutter=True),
        size_jitter=size_jitter,
        color_jitter=color_jitter,
        source=str(path),
    )
