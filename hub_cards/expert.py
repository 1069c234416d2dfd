"""The model card of an expert checkpoint (``README.md`` beside it), filled from its ``config.json``:
what is in the files, how it was made, how it scores (also as ``model-index`` metadata)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from lcla_data.files import read_json
from recorders.expert.checkpoint_config import config_env_flags
from recorders.expert.hyperparameters import nested_training_config
from recorders.expert.spec import CONFIG_NAME, PAPER_LIPSCHITZ_MEAN, PAPER_NOISE_SUCCESS_RATE, PAPER_ROOM_A

from .common import CARD_NAME, LICENSE

METRICS = (("success_rate", "Success rate"), ("spl", "SPL"), ("collision_rate", "Collision rate"))


def _row(room: str, ev: dict[str, Any]) -> str:
    o = ev["overall"]
    return (
        f"| {room} | {ev['episodes_per_goal']} x {len(ev['per_goal'])} | {o['success_rate']:.3f} | "
        f"{o['spl']:.3f} | {o['collision_rate']:.3f} | {o['timeout_rate']:.3f} |"
    )


def acceptance_lines(rows: dict[str, Any]) -> list[str]:
    """Markdown table: per room and start mode SR, SPL, collisions and the goals that failed (n failed / n)."""
    out = [
        "| room | start | episodes | SR | SPL | collision | failures (goal: failed / episodes) |",
        "|---|---|---|---|---|---|---|",
    ]
    for key, ev in rows.items():
        room, start = key.rsplit("_", 1)
        o = ev["overall"]
        if "per_goal" in ev:  # one room
            n = ev["episodes_per_goal"]
            episodes = f"{n} x {len(ev['per_goal'])}"
            fails = [
                f"{g}: {round((1 - m['success_rate']) * m['episodes'])}/{m['episodes']}"
                for g, m in ev["per_goal"].items()
                if m["success_rate"] < 1
            ]
        else:  # procedural rooms
            episodes = f"{ev['rooms']} rooms, {ev['episodes']}"
            fails = [f"{f['room'].split(':')[1]}/{f['goal']}" for f in ev["failures"]]
            fails = [
                f"{len(fails)} (room, goal) pairs below SR 1"
                + (": " + ", ".join(fails[:12]) if fails else "")
                + (" ..." if len(fails) > 12 else "")
            ]
        out.append(
            f"| {room} | {start} | {episodes} | {o['success_rate']:.3f} | {o['spl']:.3f} | "
            f"{o['collision_rate']:.3f} | {', '.join(fails) or '-'} |"
        )
    return out


def eval_results(evaluation: dict[str, Any]) -> list:
    """``{room: {"overall": {metric: value}}}`` as ``huggingface_hub.EvalResult`` rows (``model-index``)."""
    from huggingface_hub import EvalResult

    return [
        EvalResult(
            task_type="robotics",
            task_name="Object navigation",
            dataset_type=f"lcla/{room}",
            dataset_name=f"lcla {room}",
            metric_type=key,
            metric_name=name,
            metric_value=float(ev["overall"][key]),
        )
        for room, ev in evaluation.items()
        for key, name in METRICS
        if key in ev.get("overall", {})
    ]


def expert_card(directory: str | Path):
    """The ``ModelCard`` of the expert checkpoint ``directory``."""
    from huggingface_hub import ModelCard, ModelCardData

    directory = Path(directory)
    config = read_json(directory / CONFIG_NAME, "expert checkpoint config (lcla-train-expert --export_dir)")
    room = config.get("env_config", {}).get("room", "?")
    evaluation = config.get("evaluation", {})
    data = ModelCardData(
        license=LICENSE,
        library_name="lcla",
        pipeline_tag="robotics",
        tags=["lcla", "ppo", "privileged-expert", "mujoco", "vision-language-navigation"],
        model_name=f"lcla-expert-{room}",
        eval_results=eval_results(evaluation) or None,
    )
    return ModelCard(f"---\n{data.to_yaml()}\n---\n\n{_body(directory, config)}")


def write_card(directory: Path) -> Path:
    """Write ``directory/README.md`` (the expert's card); returns its path."""
    path = Path(directory) / CARD_NAME
    expert_card(directory).save(path)
    return path


def _warm_start(hp: dict[str, Any]) -> str:
    """The warm start in words, from the (nested) training config ``hp``."""
    warm, dagger = hp.get("warm_start", {}), hp.get("dagger", {})
    bc = f"behaviour cloning of the geodesic planner, {warm['episodes_per_goal']} episodes per goal"
    if warm.get("method") != "dagger":
        return bc + "."
    return (
        f"{bc} (round 0), then up to {dagger['iterations']} DAgger rounds: student rollouts "
        f"({dagger['episodes_per_goal']} per goal in the base room, {dagger['episodes_procedural']} in "
        f"the procedural rooms per round; a step is the planner's with probability {dagger['beta']} x "
        f"{dagger['beta_decay']}^(round - 1)), every visited state labelled with the planner's action "
        f"(clipped to +-{warm.get('label_clip', 1.0)}), aggregated, refit {dagger['epochs']} epochs."
    )


def _body(directory: Path, config: dict[str, Any]) -> str:
    arch, training = config["architecture"], config.get("training", {})
    evaluation = config.get("evaluation", {})
    hp = nested_training_config(training.get("config", {}))  # the shipped experts store the flat form
    lines = [
        f"# LCLA privileged expert: {config.get('env_config', {}).get('room', '?')}",
        "",
        "Stage 1 of LCLA: a PPO policy on the 159-d privileged state (goal in the body frame, velocities, "
        "50 obstacle clusters). Its hidden activations are the latent targets of Stage 2.",
        "",
        f"- Actor: `{arch['obs_dim']} -> {' -> '.join(map(str, arch['hidden_dims']))} -> {arch['action_dim']}`, "
        f"{arch['activation'].upper()}, input divided by the fixed `obs_scale`; "
        f"{config['num_parameters']:,} parameters (critic not shipped).",
        f"- Latent taps: {config['latent_taps']} (default {config['default_latent_tap']}); action = mean, "
        "clipped to [-1, 1], times the env's action scale "
        f"{config.get('action_scale')} rad/s.",
        "- Files: `model.safetensors` (weights), `config.json` (architecture, obs layout, env config, "
        "training command and config, evaluation). Load with `recorders.expert.load_expert(<this dir>)`.",
        f"- World: it acts only in the env it was trained in; evaluate or record it with `{config_env_flags(config)}`.",
        "",
        "## How it was made",
        "",
        "```bash",
        training.get("command", "?"),
        *(
            [f"# then evaluated and copied here with\n{config['export_command']}"]
            if config.get("export_command")
            else []
        ),
        "```",
        "",
        f"- Commit: `{training.get('git_commit', '?')}`; {training.get('algorithm', 'PPO')}, "
        + (
            f"{training.get('num_timesteps', '?'):,} PPO env steps at the exported checkpoint (best training "
            f"evaluation of a {hp.get('total_timesteps', 0):,}-step run, every {hp.get('eval_every', 0):,} steps, "
            f"{hp.get('eval_episodes_per_goal', '?')} episodes per goal), {hp.get('num_envs', '?')} envs, "
            if hp.get("total_timesteps", 1)
            else "no PPO fine-tune, "
        )
        + f"seed {hp.get('seed', '?')}, gamma {hp.get('ppo', {}).get('gamma', '?')}.",
        f"- Objective: the env's reward{' minus the facing maximum per step' if hp.get('subtract_max_facing') else ''}"
        f"{', minus ' + str(hp.get('collision_penalty')) + ' on a collision' if hp.get('collision_penalty') else ''}"
        " (training envs only; evaluation uses the paper's reward and terminations). Warm start: "
        + (_warm_start(hp) if hp.get("warm_start", {}).get("episodes_per_goal") else "none (PPO from scratch)."),
        f"- Training wall time (to the exported checkpoint): {training.get('wall_seconds', 0) / 60:.1f} min "
        "on 2 shared CPU cores (torch 1 thread).",
        "",
        "## Evaluation (deterministic actions, episode i of each goal uses seed "
        f"{' / '.join(sorted({str(ev.get('seed', 10_000)) for ev in evaluation.values()})) or '10000'} + i)",
        "",
        "| room | episodes | SR | SPL | collision | timeout |",
        "|---|---|---|---|---|---|",
        *[_row(room, ev) for room, ev in evaluation.items()],
        "",
        f"Room A is the training room (paper: SR {PAPER_ROOM_A['success_rate']}, SPL {PAPER_ROOM_A['spl']}, "
        f"collisions {PAPER_ROOM_A['collision_rate']}); Room B is unseen.",
        "",
    ]
    for room, ev in evaluation.items():
        lines += [
            f"<details><summary>{room} per goal</summary>",
            "",
            "| goal | SR | SPL | collision |",
            "|---|---|---|---|",
        ]
        lines += [
            f"| {g} | {m['success_rate']:.3f} | {m['spl']:.3f} | {m['collision_rate']:.3f} |"
            for g, m in ev["per_goal"].items()
        ]
        lines += ["", "</details>", ""]
    for title, rows in config.get("acceptance", {}).items():
        lines += [f"## {title}", "", *acceptance_lines(rows), ""]
    for note in config.get("card_notes", []):
        lines += [note, ""]
    analysis = config.get("analysis")
    if analysis:
        noise = PAPER_NOISE_SUCCESS_RATE
        lines += [
            "## Latent analysis (`lcla-expert-analysis`)",
            "",
            f"Rollout latents: {analysis['config']['rollout_episodes_per_goal']} episodes per goal in "
            f"{analysis['room']}. Paper: Lipschitz about {PAPER_LIPSCHITZ_MEAN} averaged over experts; SR "
            f"{' / '.join(f'{v * 100:g}%' for v in noise.values())} at sigma {' / '.join(noise)}.",
            "",
            "```",
            f"# {analysis.get('command', '')}",
            analysis["table"],
            "```",
            "",
        ]
    return "\n".join(lines)
