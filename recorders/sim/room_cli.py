"""``lcla-room``: write a procedural room as a TOML spec plus its top-down PNG.

    lcla-room --seed=7 --output=outputs/rooms
    lcla-room --seed=7 --generator.partitions_range='[2, 2]' --generator.targets_range='[12, 12]'

The TOML file is a room spec like ``rooms/room_a.toml``: ``load_room`` (or ``--env.room=<file>``) reads
it back as the same room, so a good one can be copied under ``recorders/sim/rooms/`` as a fixed spec.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

from lcla_data.cli import CommandError, run_cli

from .catalogue import load_catalogue
from .config import EnvConfig
from .mjcf import build_room_xml
from .occupancy import static_map
from .procedural import RoomGenConfig, generate_room
from .room_writer import room_to_toml
from .rooms import load_room
from .topdown import save_top_down

log = logging.getLogger(__name__)


@dataclass
class RoomCliConfig:
    """``lcla-room`` settings. Most often changed: ``seed``, ``output``."""

    seed: int = 0  # generator seed: the same seed always gives the same room
    output: Path = Path("outputs/rooms")  # directory for procedural_<seed>.toml and procedural_<seed>_top_down.png
    catalogue: Path | None = None  # object catalogue TOML (default: recorders/sim/catalogue.toml)
    png: bool = True  # also draw the top-down PNG (occupancy, objects, obstacle clusters, start)
    pixels_per_metre: int = 60  # PNG scale
    generator: RoomGenConfig = field(default_factory=RoomGenConfig)  # ranges the generator draws from


def write_room(cfg: RoomCliConfig) -> tuple[Path, Path | None]:
    """Generate, write the TOML (checked to load back as the same spec) and the PNG; returns both paths."""
    if cfg.seed < 0:  # numpy's own message ("expected non-negative integer") names no flag
        raise ValueError(f"seed: found {cfg.seed}; expected a non-negative integer (the generator seed)")
    import dataclasses

    import mujoco

    catalogue = load_catalogue(cfg.catalogue) if cfg.catalogue is not None else load_catalogue()
    spec = generate_room(cfg.seed, cfg.generator, catalogue)
    cfg.output.mkdir(parents=True, exist_ok=True)
    toml_path = cfg.output / f"{spec.name}.toml"
    toml_path.write_text(room_to_toml(spec), encoding="utf-8")
    loaded = load_room(toml_path)
    if dataclasses.replace(loaded, source=spec.source) != spec or loaded.digest != spec.digest:
        raise CommandError(f"{toml_path}: the written spec does not load back as the generated room")
    log.info(
        "wrote %s (%d targets, %d clutter, %d walls)", toml_path, len(spec.objects), len(spec.clutter), len(spec.walls)
    )
    png_path = None
    if cfg.png:
        env_cfg = EnvConfig()
        model = mujoco.MjModel.from_xml_string(build_room_xml(loaded, env_cfg))
        png_path = save_top_down(
            cfg.output / f"{spec.name}_top_down.png",
            loaded,
            static_map(loaded, env_cfg, model),
            success_radius=env_cfg.success_distance,
            pixels_per_metre=cfg.pixels_per_metre,
        )
        log.info("wrote %s", png_path)
    return toml_path, png_path


def main(argv: list[str] | None = None) -> None:
    run_cli("room", RoomCliConfig, write_room, argv)  # RoomGenerationError and RoomSpecError are ValueErrors


if __name__ == "__main__":
    main()
