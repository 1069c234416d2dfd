"""Top-down PNG of a room: occupancy, labelled objects, obstacle clusters, start, goals, paths."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from .occupancy import StaticMap
from .room_spec import RoomSpec

PALETTE = [(230, 25, 75), (60, 180, 75), (0, 130, 200), (245, 130, 48), (145, 30, 180), (70, 240, 240)]


def draw_top_down(
    spec: RoomSpec,
    static: StaticMap,
    paths: Sequence[np.ndarray] = (),
    goals: Sequence[np.ndarray] = (),
    success_radius: float = 1.5,
    pixels_per_metre: int = 60,
) -> Image.Image:
    """``paths`` are (T, 2) world xy arrays; ``goals`` the matching safe-goal positions."""
    h, w = static.occupied.shape
    scale = pixels_per_metre * static.cell
    size = (int(w * scale), int(h * scale))
    grid = np.where(static.occupied, 70, 245).astype(np.uint8)
    image = Image.fromarray(np.flipud(grid)).resize(size, Image.NEAREST).convert("RGB")
    draw = ImageDraw.Draw(image)

    def px(x: float, y: float) -> tuple[float, float]:
        col = (x - static.origin[0]) / static.cell + 0.5
        row = (y - static.origin[1]) / static.cell + 0.5
        return col * scale, size[1] - row * scale

    x0, y0, x1, y1 = spec.bounds
    draw.rectangle([px(x0, y1), px(x1, y0)], outline=(0, 120, 255), width=2)
    for obj in spec.objects:
        color = tuple(int(255 * c) for c in obj.rgba[:3])
        cx, cy = px(*obj.pos)
        draw.ellipse([cx - 6, cy - 6, cx + 6, cy + 6], fill=color, outline=(0, 0, 0))
        draw.text((cx + 8, cy - 6), obj.name, fill=(0, 0, 0))
    for cx, cy in static.clusters:
        u, v = px(cx, cy)
        draw.rectangle([u - 2, v - 2, u + 2, v + 2], fill=(255, 140, 0))
    sx, sy = px(*spec.start)
    draw.regular_polygon((sx, sy, 9), 3, fill=(0, 160, 0))
    for i, goal in enumerate(goals):
        color = PALETTE[i % len(PALETTE)]
        gx, gy = px(*goal)
        r = success_radius * pixels_per_metre
        draw.ellipse([gx - r, gy - r, gx + r, gy + r], outline=color, width=2)
        draw.line([gx - 6, gy, gx + 6, gy], fill=color, width=2)
        draw.line([gx, gy - 6, gx, gy + 6], fill=color, width=2)
    for i, path in enumerate(paths):
        if len(path) > 1:
            draw.line([px(x, y) for x, y in path], fill=PALETTE[i % len(PALETTE)], width=3)
    return image


def save_top_down(path: str | Path, *args, **kwargs) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    draw_top_down(*args, **kwargs).save(path)
    return path
