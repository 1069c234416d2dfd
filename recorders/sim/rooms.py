"""Every room by name: ``load_room`` reads a fixed TOML spec (``room_spec``) or generates a procedural room
(``procedural``); the env, the prompts, recording and evaluation all load rooms through it."""

from __future__ import annotations

from pathlib import Path

from .procedural import PREFIX, parse_procedural, procedural_room
from .room_spec import RoomSpec, load_toml_room


def load_room(room: str | Path) -> RoomSpec:
    """Load a room by name (``"room_a"``, ``"room_b"``), by path to a TOML spec, or generate one:
    ``"procedural:<seed>"`` (``procedural.py``)."""
    if isinstance(room, str) and room.startswith(PREFIX):
        return procedural_room(parse_procedural(room))
    return load_toml_room(room)
