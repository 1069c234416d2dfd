"""``results.md`` of the results preset, generated from what the run measured (never typed): the main table in
the paper's layout beside the paper's numbers, Habitat's ObjectNav metrics, per-goal tables, the acceptance
rows of the issue, training curves (PNG), each stage's wall time, the machine and the exact command."""

from __future__ import annotations

import json
import math
import os
import platform
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

from models.eval.tables import main_table
from models.policy_types import POLICY_TYPES

ROOMS = ("room_a", "room_b")
ROOM_LABEL = {"room_a": "Room A", "room_b": "Room B (zero-shot)"}
LABEL = {"expert": "Privileged PPO (expert v5)", "lcbc": "LCBC", "pela": "PELA", "lclaa": "LCLA (LCLAA)"}
# The acceptance table (fresh seeds, >= 10 episodes per goal, both protocols): room -> target.
TARGET_SR = {"room_a": 0.80, "room_b": 0.60}
TARGET_COLLISIONS = {"room_a": 0.15, "room_b": 0.25}
TARGET_MARGIN = 0.10


def _pct(x: float | None) -> str:
    return "--" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f}"


def _num(x: float | None, digits: int = 3) -> str:
    return "--" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def load_rows(summary: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """protocol -> policy key -> the row of that policy's ``results.json``."""
    rows: dict[str, dict[str, Any]] = {}
    for evaluated in summary["evaluated"].values():
        results = json.loads(Path(evaluated["results"]).read_text())
        for protocol, per_policy in results["protocols"].items():
            for key, row in per_policy.items():
                rows.setdefault(protocol, {})[key] = row
    return rows


def pooled(room: str, protocols: dict[str, dict[str, Any]], name: str) -> dict[str, float]:
    """One room's summary over both protocols (episode-weighted)."""
    parts = [p[name][room] for p in protocols.values() if name in p and room in p[name]]
    total = sum(p["episodes"] for p in parts)
    keys = [k for k in parts[0] if k != "episodes"] if parts else []
    return {**{k: sum(p[k] * p["episodes"] for p in parts) / max(total, 1) for k in keys}, "episodes": total}


def field_table(rows: dict[str, Any], protocol: str) -> str:
    lines = [
        f"**Protocol {protocol}: every metric** (SR, SPL, collisions and timeouts as in the paper; SoftSPL and "
        "the geodesic distance to the goal at the end (m) as in Habitat's ObjectNav)",
        "",
        "| Method | Room | Episodes | SR (%) | SPL | SoftSPL | Coll. (%) | Timeout (%) | Dist. to goal (m) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for key in ("expert", "lcbc", "pela", "lclaa"):
        if key not in rows:
            continue
        for room in ROOMS:
            m = rows[key].get(room)
            if m:
                lines.append(
                    f"| {LABEL[key]} | {ROOM_LABEL[room]} | {m['episodes']} | {_pct(m['success_rate'])} | "
                    f"{_num(m['spl'])} | {_num(m.get('soft_spl'))} | {_pct(m['collision_rate'])} | "
                    f"{_pct(m['timeout_rate'])} | {_num(m.get('distance_to_goal'), 2)} |"
                )
    return "\n".join(lines) + "\n"


def per_goal_table(rows: dict[str, Any], protocol: str, room: str) -> str:
    keys = [k for k in ("expert", "lcbc", "pela", "lclaa") if k in rows and room in rows[k].get("per_goal", {})]
    if not keys:
        return ""
    goals = list(rows[keys[0]]["per_goal"][room])
    lines = [
        f"**{ROOM_LABEL[room]}, protocol {protocol}: SR (%) / collisions (%) / SoftSPL per goal**",
        "",
        "| Goal | " + " | ".join(LABEL[k] for k in keys) + " |",
        "|---" * (len(keys) + 1) + "|",
    ]
    for goal in goals:
        cells = []
        for k in keys:
            m = rows[k]["per_goal"][room].get(goal)
            cells.append(
                f"{_pct(m['success_rate'])} / {_pct(m['collision_rate'])} / {_num(m.get('soft_spl'), 2)}" if m else "--"
            )
        lines.append(f"| {goal} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def acceptance_table(protocols: dict[str, dict[str, Any]]) -> str:
    lines = ["| Row (both protocols pooled) | Room A | target | Room B | target |", "|---|---|---|---|---|"]
    if "lclaa" not in next(iter(protocols.values()), {}):
        return ""
    lcla = {room: pooled(room, protocols, "lclaa") for room in ROOMS}
    cells = [
        f"{_pct(lcla[r]['success_rate'])} % ({lcla[r]['episodes']} ep.) | >= {_pct(TARGET_SR[r])} %" for r in ROOMS
    ]
    lines.append("| LCLA SR | " + " | ".join(cells) + " |")
    for other in ("pela", "lcbc"):
        if other not in next(iter(protocols.values())):
            continue
        cells = []
        for room in ROOMS:
            gap = lcla[room]["success_rate"] - pooled(room, protocols, other)["success_rate"]
            cells.append(f"{100 * gap:+.1f} points | >= +{100 * TARGET_MARGIN:.0f}")
        lines.append(f"| LCLA over {LABEL[other]} | " + " | ".join(cells) + " |")
    cells = [f"{_pct(lcla[r]['collision_rate'])} % | <= {_pct(TARGET_COLLISIONS[r])} %" for r in ROOMS]
    lines.append("| Collisions of LCLA | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _sr_cells(by_protocol: dict[str, dict[str, Any]]) -> str:
    """'A / B' SR per protocol from {protocol: {room: summary}}."""
    return " | ".join(_ab(by_protocol[p]) for p in by_protocol)


def _ab(by_room: dict[str, Any]) -> str:
    return f"{_pct(by_room['room_a']['success_rate'])} / {_pct(by_room['room_b']['success_rate'])}"


def analysis_section(summary: dict[str, Any], protocols: dict[str, dict[str, Any]]) -> str:
    """The measurements of ``models.results_analysis`` as tables (SR Room A / Room B per protocol)."""
    found = summary["analysis"]
    names = list(protocols)
    episodes = summary.get("analysis_episodes_per_goal")
    lines = []
    hint = found.get("hint")
    if hint:
        lines += [
            "**1. The pursuit-hint slot.** Over the "
            f"{hint['frames']} recorded states, zeroing the last obstacle slot (the planner's pursuit point) moves the "
            f"expert's 256-d latent by {100 * hint['latent_relative_change_mean']:.0f} % of its norm on average "
            f"(median {100 * hint['latent_relative_change_median']:.0f} %) and its action by an MSE of "
            f"{hint['action_mse']:.4f} (the actions' mean square is {hint['action_mse_scale']:.4f}).",
            "",
        ]
    header = "| Agent | " + " | ".join(f"SR A / B (%), {p}" for p in names) + " |"
    rule = "|---" * (len(names) + 1) + "|"
    rows = []
    if "expert" in next(iter(protocols.values()), {}):
        rows.append("| expert v5 (main evaluation) | " + " | ".join(_ab(protocols[p]["expert"]) for p in names) + " |")
    if hint:
        rows.append("| expert v5, hint slot zeroed | " + _sr_cells(hint["sr_without_hint"]) + " |")
    for name, item in (found.get("latent_noise") or {}).items():
        rows.append(
            f"| expert v5 + N(0, {item['sigma']:.3f}^2) on z (= {LABEL.get(name, name)}'s validation latent "
            f"RMSE) | " + _sr_cells(item["sr"]) + " |"
        )
    oracle = found.get("oracle")
    if oracle:
        rows.append(
            f"| oracle: the alignment recipe on the privileged state (MLP, {oracle['parameters'] / 1e6:.2f} M, "
            f"train cosine {oracle['train_latent_cosine']:.3f}) | " + _sr_cells(oracle["sr"]) + " |"
        )
    for row in (found.get("oracle_online") or {}).get("rounds", [])[1:]:
        rows.append(
            f"| oracle after on-policy round {row['round']} (beta {row['beta']:g}, {row['aggregate_frames']} "
            f"states) | " + _sr_cells(row["sr"]) + " |"
        )
    for key in POLICY_TYPES:
        if key in next(iter(protocols.values()), {}):
            rows.append(
                f"| {LABEL[key]} (main evaluation) | " + " | ".join(_ab(protocols[p][key]) for p in names) + " |"
            )
    for fraction, item in (found.get("scale") or {}).items():
        results = json.loads(Path(item["results"]).read_text())["protocols"]
        rows.append(
            f"| {LABEL['lclaa']} on {float(fraction):g} of the training episodes | "
            + " | ".join(_ab(results[p]["lclaa"]) for p in names if p in results)
            + " |"
        )
    control = found.get("expert_v1")
    if control:
        results = json.loads(Path(control["results"]).read_text())["protocols"]
        cosine = _num(control["validation"].get("latent_cosine"))
        for key, label in (
            ("expert", "control: expert v1 (no hint) in its own world (V0_WORLD)"),
            ("lclaa", f"control: {LABEL['lclaa']} aligned to expert v1 there (validation latent cosine {cosine})"),
        ):
            rows.append(f"| {label} | " + " | ".join(_ab(results[p][key]) for p in names if p in results) + " |")
    lines += [
        f"**2. Success rates of the diagnostic agents** ({episodes or '--'} episodes per goal, room and protocol "
        "for the diagnostics (seeds eval_seed + i, the first of the main evaluation's), every goal; the main "
        "evaluation's rows (10 per goal) for comparison)",
        "",
        header,
        rule,
        *rows,
        "",
    ]
    val_rows = [
        f"| {LABEL.get(k, k)} | {_num(v['validation'].get('latent_cosine'))} | "
        f"{_num(v['validation'].get('latent_mse'), 4)} | {_num(v['validation'].get('action_mse'), 4)} |"
        for k, v in summary["trained"].items()
        if v.get("validation")
    ]
    lines += [
        "**3. Latent error into action error** (held-out validation episodes, the camera view; the expert's head "
        "on the true latent gives action MSE 0 by construction)",
        "",
        "| Policy | latent cosine | latent MSE | action MSE through the head (LCBC: its own) |",
        "|---|---|---|---|",
        *val_rows,
        "",
    ]
    return "\n".join(lines + backbone_probe_section(summary) + reading_section(summary, protocols))


def _sr(by_protocol: dict[str, dict[str, Any]], room: str) -> float:
    """One room's SR over the protocols of ``{protocol: {room: summary}}`` (episode-weighted)."""
    return pooled(room, {p: {"x": rooms} for p, rooms in by_protocol.items()}, "x")["success_rate"]


def _both(by_protocol: dict[str, dict[str, Any]]) -> str:
    return f"{_pct(_sr(by_protocol, 'room_a'))} / {_pct(_sr(by_protocol, 'room_b'))} %"


def _share(policy: dict[str, dict[str, Any]], expert: dict[str, dict[str, Any]]) -> float:
    """The policy's SR as a fraction of its expert's, both rooms summed (rows as ``_sr`` takes them)."""
    return sum(_sr(policy, r) for r in ROOMS) / max(sum(_sr(expert, r) for r in ROOMS), 1e-9)


def _policy_rows(results: str, key: str) -> dict[str, dict[str, Any]]:
    return {p: rows[key] for p, rows in json.loads(Path(results).read_text())["protocols"].items() if key in rows}


def _first_episodes(episodes: str, n: int) -> dict[str, dict[str, Any]]:
    """``{protocol: {room: {success_rate, episodes}}}`` of an ``episodes.jsonl`` over its first ``n`` episodes per goal
    (the seeds the diagnostics ran: a like-for-like row for them)."""
    found: dict[str, dict[str, list[float]]] = {}
    for line in Path(episodes).read_text().splitlines():
        row = json.loads(line)
        if row["index"] < n:
            found.setdefault(row["protocol"], {}).setdefault(row["room"], []).append(row["is_success"])
    return {
        p: {r: {"success_rate": sum(x) / len(x), "episodes": len(x)} for r, x in rooms.items()}
        for p, rooms in found.items()
    }


def reading_section(summary: dict[str, Any], protocols: dict[str, dict[str, Any]]) -> list[str]:
    """What the measurements above say, as sentences built from their numbers (SR Room A / B, both protocols
    pooled); each claim is printed only where its numbers hold."""
    found, out = summary["analysis"], []
    main = {p: rows["lclaa"] for p, rows in protocols.items() if "lclaa" in rows}
    if not main:
        return []
    lcla = _both(main)
    n = summary.get("analysis_episodes_per_goal")
    episodes = (summary.get("evaluated", {}).get("lclaa") or {}).get("episodes")
    same = _first_episodes(episodes, n) if n and episodes and Path(episodes).is_file() else None
    if same:  # the main evaluation on the diagnostics' own seeds
        lcla += f" (on the diagnostics' {n} seeds per goal: {_both(same)})"
    same = same or main
    hint, oracle = found.get("hint"), found.get("oracle")
    if hint:
        out.append(f"- The expert without the pursuit-hint slot reaches {_both(hint['sr_without_hint'])}.")
    for name, item in (found.get("latent_noise") or {}).items():
        line = (
            f"- Independent per-step latent error of {LABEL.get(name, name)}'s validation size leaves the expert at "
            f"{_both(item['sr'])}"
        )
        noise_ok = min(_sr(item["sr"], r) for r in ROOMS) >= 0.9
        policy = {p: rows[name] for p, rows in protocols.items() if name in rows}
        if noise_ok and policy and max(pooled(r, protocols, name)["success_rate"] for r in ROOMS) < 0.8:
            line += (
                f", where {LABEL.get(name, name)} itself reaches {_both(policy)}: the size of its error is not what "
                "fails, its structure is (errors that persist along a trajectory and grow off the recorded states)"
            )
        out.append(line + ".")
    rounds = (found.get("oracle_online") or {}).get("rounds", [])
    recipe_ok = len(rounds) > 1 and min(_sr(rounds[-1]["sr"], r) for r in ROOMS) >= 0.95
    if oracle:
        line = f"- On the privileged state the same recipe reaches {_both(oracle['sr'])} offline"
        if len(rounds) > 1:
            line += f", and {_both(rounds[-1]['sr'])} after {rounds[-1]['round']} on-policy rounds"
        out.append(line + f"; on lcla-tiny's frames LCLA (main evaluation) reaches {lcla}.")
    scale, data_flat = found.get("scale") or {}, False
    if scale:
        curve = {float(f): _policy_rows(item["results"], "lclaa") for f, item in scale.items()} | {1.0: same}
        points = "; ".join(f"{f:g}: {_both(rows)}" for f, rows in sorted(curve.items()))
        spread = max(
            max(_sr(r, room) for r in curve.values()) - min(_sr(r, room) for r in curve.values()) for room in ROOMS
        )
        data_flat = spread < 0.10
        out.append(
            f"- Data: LCLA on a fraction of the training episodes (the diagnostics' seeds), {points}"
            + (
                f": flat within {100 * spread:.0f} points, more data of this kind is not the lever here."
                if data_flat
                else "."
            )
        )
    control, hint_not_it = found.get("expert_v1"), False
    if control:
        v1 = _policy_rows(control["results"], "expert")
        aligned = _policy_rows(control["results"], "lclaa")
        v5 = {p: rows["expert"] for p, rows in protocols.items() if "expert" in rows}
        share = {"v1": _share(aligned, v1), "v5": _share(same, v5)}
        hint_not_it = share["v1"] <= share["v5"]
        out.append(
            f"- Control without the hint: expert v1 reaches {_both(v1)} in its world, LCLA aligned to it "
            f"{_both(aligned)}, {100 * share['v1']:.0f} % of its expert's SR (aligned to v5, on the same seeds: "
            f"{100 * share['v5']:.0f} %)"
            + (": removing the hint does not bring LCLA closer to its expert." if hint_not_it else ".")
        )
    if recipe_ok and data_flat and hint_not_it and max(_sr(main, r) for r in ROOMS) < 0.8:
        out.append(
            "- So what limits LCLA here is neither the recipe (on the state, with on-policy rounds, it reaches the "
            "expert), nor the hint, nor the amount of data: it is what the backbone's frame embeddings tell about "
            "the robot's state. What is left to change is the backbone (the paper's SigLIP2: docs/reproducing.md; "
            "or a better lcla-tiny); image on-policy rounds on these embeddings are measured in docs/online.md."
        )
    return ["", "**5. Reading the measurements** (SR Room A / Room B, both protocols pooled)", "", *out, ""]


def backbone_probe_section(summary: dict[str, Any]) -> list[str]:
    """The backbone's own goal probe (``probe.json`` beside its weights, ``lcla-pretrain-tiny``'s probe): top-1 of
    the room's goal prompts against camera frames, per room and light, next to chance and the untrained backbone."""
    probe = Path(str(summary.get("backbone", ""))) / "probe.json"
    if not probe.is_file():
        return []
    found = json.loads(probe.read_text())
    rows = [
        f"| {ROOM_LABEL.get(r['room'], r['room'])} | {r['light']} | {r['labels']} | {r['frames']} | "
        f"{_pct(r['chance'])} | {_pct(r['baseline_top1'])} | {_pct(r['top1'])} |"
        for r in found["rows"]
    ]
    return [
        "",
        f"**4. The backbone.** Its goal probe ({probe.name} beside the weights): which of the room's goal prompts "
        f'("{found["template"]}") a camera frame matches best, top-1. The policies read goals through these '
        "embeddings; a goal the backbone confuses is a goal the policy has to find by wandering.",
        "",
        "| Room | light | goals | frames | chance (%) | untrained backbone (%) | backbone (%) |",
        "|---|---|---|---|---|---|---|",
        *rows,
        "",
    ]


def plot_curves(summary: dict[str, Any], path: Path) -> Path | None:
    """Validation loss, latent cosine and action MSE per epoch of every trained policy, one PNG."""
    import csv

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = (
        ("loss", "validation loss"),
        ("latent_cosine", "latent cosine (validation)"),
        ("action_mse", "action MSE (validation)"),
    )
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6), dpi=100)
    drawn = False
    for name, trained in summary["trained"].items():
        log = Path(trained["train_dir"]) / "val_log.csv"
        if not log.is_file():
            continue
        rows = list(csv.DictReader(log.open()))
        for ax, (key, title) in zip(axes, panels, strict=True):
            points = [(int(r["epoch"]), float(r[key])) for r in rows if r.get(key) not in (None, "")]
            if points:
                ax.plot(*zip(*points, strict=True), "o-", label=LABEL.get(name, name))
                ax.set_title(title)
                ax.set_xlabel("epoch")
                ax.grid(alpha=0.3)
                drawn = True
    if not drawn:
        plt.close(fig)
        return None
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def machine() -> str:
    model = "unknown CPU"
    try:
        model = next(
            line.split(":", 1)[1].strip()
            for line in Path("/proc/cpuinfo").read_text().splitlines()
            if line.startswith("model name")
        )
    except (OSError, StopIteration):
        pass
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    return f"{model}, {os.cpu_count()} cores, {platform.system()} {platform.machine()}; load average at the end {load}"


def commit() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            cwd=Path(__file__).parent,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _rows_device(rows: dict[str, Any]) -> str | None:
    """The device the rows record (None if a row predates the field: the run's ``--device`` then names it)."""
    devices = {str(r["device"]) for r in rows.values() if r.get("device")}
    return ", ".join(sorted(devices)) if devices and all(r.get("device") for r in rows.values()) else None


def write_report(out: Path, summary: dict[str, Any], docs: bool = False, argv: list[str] | None = None) -> Path:
    """``out/results.md`` (and ``docs/results.md`` with ``docs``) from ``summary`` and the files it names."""
    protocols = load_rows(summary)
    curves = plot_curves(summary, out / "results_curves.png")
    stage_rows = "\n".join(f"| {k} | {v / 60:.1f} |" for k, v in summary["stage_seconds"].items())
    total = sum(summary["stage_seconds"].values())
    params = {k: row.get("params", {}).get("adapter") for p in protocols.values() for k, row in p.items()}
    widths = ", ".join(f"{k}: {' '.join(v)}" for k, v in summary["policy_args"].items()) or "the paper's"
    command = " ".join(["lcla-demo", *(argv if argv is not None else sys.argv[1:])])
    parts = [
        "# Results: the paper's main table in our world, on two CPU cores",
        "",
        "Generated by `make results` (`lcla-demo --preset=results`, `models/results.py`) from the run's own files; "
        "do not edit by hand.",
        "",
        f"- Scale: {summary['frames']} frames in {summary['episodes_recorded']} expert episodes of Room A (random "
        f"starts), 4 augmented views per frame (5 samples per frame), {summary['epochs']} epochs, backbone "
        f"{summary['backbone_note']}.",
        f"- Adapter widths: {widths} (the paper's H = 512 is sized for SigLIP2's 768-d, 196-patch tokens; lcla-tiny "
        "has 128-d tokens and 49 patches). Trained parameters: "
        + ", ".join(f"{LABEL.get(k, k)} {v / 1e6:.2f} M" for k, v in params.items() if v)
        + ".",
        f"- Evaluation: every goal of both rooms, {summary['eval']['episodes_per_goal']} episodes per goal, room and "
        f"protocol, env seeds {summary['eval']['seed']} + i (never a recording seed), protocols "
        f"{', '.join(summary['eval']['protocols'])}.",
        f"- Machine: {machine()}.",
        f"- Commit: {commit()}; command: `{command}`.",
        "",
        "## Acceptance rows (the issue's table)",
        "",
        acceptance_table(protocols),
        "## Main table (the paper's layout, ours beside the paper's)",
        "",
    ]
    for protocol, rows in protocols.items():
        parts += [main_table(rows, protocol, _rows_device(rows) or summary.get("device")), ""]
    parts += ["## Every metric", ""]
    for protocol, rows in protocols.items():
        parts += [field_table(rows, protocol), ""]
    parts += ["## Per goal", ""]
    for protocol, rows in protocols.items():
        for room in ROOMS:
            table = per_goal_table(rows, protocol, room)
            if table:
                parts += [table, ""]
    parts += ["## Training curves", ""]
    if curves is not None:
        parts += ["![validation loss, latent cosine and action MSE per epoch](results_curves.png)", ""]
    for name, trained in summary["trained"].items():
        v = trained.get("validation") or {}
        parts.append(f"- {LABEL.get(name, name)}: last validation " + ", ".join(f"{k} {x:.4f}" for k, x in v.items()))
    parts += [
        "",
        "## Wall time per stage",
        "",
        "| stage | minutes |",
        "|---|---|",
        stage_rows,
        f"| **all stages** | {total / 60:.1f} |",
        "",
    ]
    if summary.get("skipped_stages"):
        parts += [
            f"Stages finished by an earlier invocation and skipped by the last one: "
            f"{', '.join(summary['skipped_stages'])} (their minutes are the earlier run's).",
            "",
        ]
    if summary.get("analysis"):
        parts += ["## Where the gap to the expert comes from", "", analysis_section(summary, protocols), ""]
    text = "\n".join(parts)
    report = out / "results.md"
    report.write_text(text)
    if docs:
        target = Path("docs")
        target.mkdir(exist_ok=True)
        (target / "results.md").write_text(text)
        if curves is not None:
            shutil.copyfile(curves, target / "results_curves.png")
    return report
