"""Markdown tables laid out like the paper's, ours first and the paper's numbers (``recorders.expert.spec``)
in a second block beside them."""

from __future__ import annotations

import math
from typing import Any

from recorders.expert.spec import PAPER_LATENT_DIM_ROOM_B, PAPER_MAIN_TABLE, PAPER_ROBUSTNESS_ROOM_B

from .stock import STOCK_PREFIX, stock_label

MAIN_ROWS = ("expert", "lcbc", "pela", "lclaa")  # the paper's row order (Privileged PPO, LCBC, PELA, LCLA)
ROOMS = ("room_a", "room_b")


def _pct(x: float | None) -> str:
    return "--" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f}"


def _num(x: float | None, digits: int = 3) -> str:
    return "--" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def _main_block(title: str, rows: list[tuple[str, dict[str, Any]]]) -> list[str]:
    lines = [
        f"**{title}**",
        "",
        "| Method | A SR (%) | A SPL | A Coll. (%) | B SR (%) | B SPL | B Coll. (%) | Params (M) | Inference (ms) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for label, row in rows:
        cells = [label]
        for room in ROOMS:
            m = row.get(room)
            cells += [_pct(m["success_rate"]), _num(m["spl"]), _pct(m["collision_rate"])] if m else ["--"] * 3
        cells += [row.get("params", "--"), row.get("inference", "--")]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


PRIVILEGED_MARK = " [privileged state]"  # a row whose policy reads observation.environment_state at evaluation


def row_label(key: str, row: dict[str, Any]) -> str:
    """A main-table row's label: ``row["label"]`` where ``lcla-eval`` wrote one, else the paper's name of the policy
    (``row["policy"]``, or the key of rows written before rows carried it), a stock baseline's name, or the key."""
    name = row.get("policy", key)
    label = row.get("label") or PAPER_MAIN_TABLE.get(name, {}).get("label") or stock_label(name) or name
    return label + (PRIVILEGED_MARK if row.get("privileged_state") and PRIVILEGED_MARK not in label else "")


def main_table(results: dict[str, dict[str, Any]], protocol: str, device: str | None = None) -> str:
    """``results``: row key (one per checkpoint: ``lcla-eval`` keys a checkpoint by its policy name, expert, lcbc,
    pela, lclaa, stock_act, ..., or by name and checkpoint where two share a name) -> {room: summary, "params":
    counts, "inference_ms": stage ms, "policy", "label", "device", "privileged_state"}. Ours, then the paper's
    main table. ``device``: where inference was timed (default: what the rows record)."""
    order = {name: i for i, name in enumerate(MAIN_ROWS)}
    keys = sorted(results, key=lambda k: order.get(results[k].get("policy", k), len(MAIN_ROWS)))  # stable: run order
    ours = []
    for key in keys:
        r = results[key]
        params, ms = r.get("params", {}), r.get("inference_ms", {})
        ours.append(
            (
                row_label(key, r),
                {
                    **{room: r.get(room) for room in ROOMS},
                    "params": (
                        f"{params.get('adapter', 0) / 1e6:.2f} ({params.get('total', 0) / 1e6:.2f} with backbone)"
                    ),
                    "inference": (
                        f"{ms['total']:.2f} (bb {ms['backbone']:.2f} / ad {ms['adapter']:.2f} / hd {ms['head']:.2f})"
                        if ms
                        else "--"
                    ),
                },
            )
        )
    paper = [
        (
            p["label"],
            {
                "room_a": p["room_a"],
                "room_b": p["room_b"],
                "params": f"{p['params_m']}",
                "inference": f"{p['inference_ms']:.2f}",
            },
        )
        for k, p in PAPER_MAIN_TABLE.items()
    ]
    stock = [row_label(k, results[k]) for k in keys if str(results[k].get("policy", k)).startswith(STOCK_PREFIX)]
    paper += [(label, {}) for label in stock]  # not in the paper: every cell "--"
    devices = (
        [device] if device else list(dict.fromkeys(str(results[k]["device"]) for k in keys if results[k].get("device")))
    )
    where = ", ".join(devices) or "device not recorded"
    lines = _main_block(f"Ours (protocol {protocol}; inference ms per batched step, {where})", ours)
    lines += [""] + _main_block("Paper (RTX 4090, IsaacSim running)", paper)
    if stock:
        lines += [
            "",
            f"{', '.join(stock)}: stock LeRobot baselines (`lerobot-train`) trained on the same "
            "recording; not in the paper. ACT and diffusion read no prompt (no language input), so they "
            "cannot tell the goals apart. Params: all but / with the vision backbone.",
        ]
    marked = [label for label, _ in ours if label.endswith(PRIVILEGED_MARK)]
    if marked:
        lines += [
            "",
            f"{', '.join(marked)}: trained on `observation.environment_state`, so at evaluation it is fed "
            "the simulator's privileged state (goal and obstacle positions), which the vision policies "
            "never see: an upper-bound row, not a vision baseline.",
        ]
    return "\n".join(lines) + "\n"


def latent_dim_table(results: dict[int, dict[str, float]], protocol: str) -> str:
    """``results``: d_z -> Room B summary of the LCLAA checkpoint trained at that width."""
    lines = [
        f"**LCLAA by latent width, Room B (protocol {protocol})**",
        "",
        "| d_z | SR (%) | SPL | paper SR (%) | paper SPL |",
        "|---|---|---|---|---|",
    ]
    for dz in sorted(set(results) | set(PAPER_LATENT_DIM_ROOM_B)):
        ours, paper = results.get(dz), PAPER_LATENT_DIM_ROOM_B.get(dz)
        lines.append(
            f"| {dz} | {_pct(ours['success_rate']) if ours else '--'} | "
            f"{_num(ours['spl']) if ours else '--'} | {_pct(paper['success_rate']) if paper else '--'} | "
            f"{_num(paper['spl']) if paper else '--'} |"
        )
    return "\n".join(lines) + "\n"


def robustness_table(results: dict[str, dict[str, Any]], protocol: str) -> str:
    """``results``: checkpoint -> {"label": backbone label, "identity": siglip2 / siglip / clip / lcla-tiny,
    "conditions": condition (``default``, light levels, ``camera_-0.2``, ``camera_+0.2``) -> Room B summary}.
    Each row pairs ours with the paper's where the paper reports that backbone (by identity)."""
    lines = [
        f"**LCLA in Room B by backbone and condition (protocol {protocol})**",
        "",
        "| Backbone | Condition | SR (%) | SPL | paper SR (%) | paper SPL |",
        "|---|---|---|---|---|---|",
    ]
    for row in results.values():
        paper = PAPER_ROBUSTNESS_ROOM_B.get(row.get("identity"), {})
        for condition, m in row["conditions"].items():
            ref = paper.get(condition)
            lines.append(
                f"| {row['label']} | {condition} | {_pct(m['success_rate'])} | {_num(m['spl'])} | "
                f"{_pct(ref[0]) if ref else '--'} | {_num(ref[1]) if ref else '--'} |"
            )
    return "\n".join(lines) + "\n"


def noise_table(results: dict[float, dict[str, float]], room: str, paper: dict[str, float]) -> str:
    """``results``: sigma -> summary of the expert with N(0, sigma^2 I) added to its latent."""
    lines = [
        f"**Expert under latent noise, {room}**",
        "",
        "| sigma | SR (%) | SPL | Coll. (%) | paper SR (%) |",
        "|---|---|---|---|---|",
    ]
    for sigma, m in sorted(results.items()):
        ref = paper.get(str(int(sigma))) if sigma > 0 else None
        lines.append(
            f"| {sigma:g} | {_pct(m['success_rate'])} | {_num(m['spl'])} | {_pct(m['collision_rate'])} | "
            f"{_pct(ref) if ref is not None else '--'} |"
        )
    return "\n".join(lines) + "\n"
