"""Every command refuses a bad input in one line and leaves every file as it was: one table, one test.

Each case builds its bad input from a good tiny artefact (a copy, then one change), runs the command in process
through its ``main(argv)``, and asserts: exit code 1 (``SystemExit`` with the message, as ``run_cli`` ends), one
short line ``lcla-<verb>: error: ...`` holding the case's fragment, and every file the command was pointed at
byte-identical afterwards (an output directory it was given still absent). A new command adds its rows here.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

from lcla_data import schema

EVAL_FLAGS = [
    "--episodes_per_goal=1",
    "--goals=[green_sofa]",
    "--rooms=[room_a]",
    "--progress=false",
    "--env.image_size=[64,64]",
    f"--env.episode_seconds={6 / schema.FPS}",
]
PWNED = "pwned"  # what the crafted processor step would create in its checkpoint, were it ever imported and run


# ---------------------------------------------------------------------------------------------- good artefacts
@pytest.fixture(scope="module")
def artefacts(policy_checkpoints, stock_checkpoint, shared_dataset, eval_backbone, tmp_path_factory) -> dict[str, Path]:
    """The good inputs the cases spoil (read-only here: a case copies what it changes): lcla and stock checkpoints,
    an expert checkpoint directory, a finished lcla-eval run and a finished lcla-eval run of the pela checkpoint,
    a tiny recording (not augmented) and the tiny backbone the checkpoints use."""
    from models.eval.evaluate import LclaEvalConfig, run_eval
    from recorders.expert.spec import DEFAULT_CHECKPOINT
    from recorders.sim import EnvConfig

    root = tmp_path_factory.mktemp("bad-inputs")
    shutil.copytree(DEFAULT_CHECKPOINT, root / "expert")
    for name, policy in (("run", "expert"), ("pela_run", str(policy_checkpoints["pela"]))):
        run_eval(
            LclaEvalConfig(
                policies=[policy],
                episodes_per_goal=1,
                goals=["green_sofa"],
                rooms=["room_a"],
                env=EnvConfig(domain_randomization=False, image_size=(64, 64), episode_seconds=6 / schema.FPS),
                output_dir=root / name,
                progress=False,
            )
        )
    return {
        **policy_checkpoints,
        "stock": stock_checkpoint,
        "expert": root / "expert",
        "run": root / "run",
        "pela_results": root / "pela_run" / "main" / "results.json",
        "dataset": shared_dataset,
        "backbone": eval_backbone,
    }


def _copy(source: Path, tmp: Path, name: str) -> Path:
    target = tmp / name
    (shutil.copytree if source.is_dir() else shutil.copy)(source, target)
    return target


def _edit_json(path: Path, change: Callable[[dict], None]) -> None:
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data, indent=2))


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _processor_step(checkpoint: Path, step: dict) -> None:
    _edit_json(checkpoint / "policy_preprocessor.json", lambda p: p["steps"].__setitem__(0, step))


# ---------------------------------------------------------------------------------------------- the cases
@dataclass(frozen=True)
class Case:
    """``build(artefacts, tmp)`` makes the bad input and returns (argv after the command's name, paths that must
    stay byte-identical or absent)."""

    id: str
    main: str  # module whose main(argv) is the command
    build: Callable[[dict[str, Path], Path], tuple[list[str], list[Path]]]
    fragment: str
    verb: str = "eval"  # the line starts "lcla-<verb>: error: "


def _eval_on(name: str, spoil: Callable[[Path], None] | None = None, extra: tuple[str, ...] = ()):
    """An lcla-eval case on a copy of artefact ``name`` (spoiled by ``spoil``), output to a fresh directory."""

    def build(art: dict[str, Path], tmp: Path) -> tuple[list[str], list[Path]]:
        source = _copy(art[name], tmp, name)
        if spoil is not None:
            spoil(source)
        path = f"expert:{source}" if name == "expert" else str(source)
        return [f"--policies=[{path}]", *EVAL_FLAGS, *extra, f"--output_dir={tmp / 'out'}"], [source, tmp / "out"]

    return build


def _eval_again(spoil: Callable[[Path], None] | None = None, extra: tuple[str, ...] = ()):
    """lcla-eval over a copy of a finished run's output directory (spoiled by ``spoil``), with that run's flags."""

    def build(art: dict[str, Path], tmp: Path) -> tuple[list[str], list[Path]]:
        out = _copy(art["run"], tmp, "run")
        if spoil is not None:
            spoil(out / "main")
        return ["--policies=[expert]", *EVAL_FLAGS, *extra, f"--output_dir={out}"], [out]

    return build


def _eval_missing_second(art: dict[str, Path], tmp: Path) -> tuple[list[str], list[Path]]:
    return (
        [f"--policies=[expert,{tmp / 'missing'}]", *EVAL_FLAGS, f"--output_dir={tmp / 'out'}"],
        [tmp / "out", tmp / "missing"],
    )


def _card_on(name: str, spoil: Callable[[Path], None] | None = None, results: Callable | None = None):
    """An lcla-card policy case on a copy of checkpoint ``name`` (spoiled) and, with ``results(art, tmp)``, an
    --eval_json; the checkpoint copy must get no README.md."""

    def build(art: dict[str, Path], tmp: Path) -> tuple[list[str], list[Path]]:
        source = _copy(art[name], tmp, name)
        if spoil is not None:
            spoil(source)
        argv, watched = ["policy", f"--path={source}"], [source]
        if results is not None:
            eval_json, source_of_rows = results(art, tmp)
            argv.append(f"--eval_json={eval_json}")
            watched += [eval_json, source_of_rows]
        return argv, watched

    return build


def _incomplete_results(art: dict[str, Path], tmp: Path) -> tuple[Path, Path]:
    results = _copy(art["pela_results"], tmp, "results.json")
    _edit_json(results, lambda r: r.__setitem__("complete", False))
    return results, art["pela"]


def _card_eval_other_checkpoint(art: dict[str, Path], tmp: Path) -> tuple[list[str], list[Path]]:
    """The finished run's rows name the session's pela checkpoint; the card is for another pela checkpoint."""
    other = _copy(art["pela"], tmp, "other_pela")
    results = art["pela_results"]
    return ["policy", f"--path={other}", f"--eval_json={results}"], [other, results, art["pela"]]


def _first_data_file(dataset: Path) -> Path:
    return sorted((dataset / "data").glob("chunk-*/file-*.parquet"))[0]


def _on_dataset(argv: Callable[[Path], list[str]], spoil: Callable[[Path], None] | None = None):
    """A case on a copy of the tiny recording (spoiled by ``spoil``): ``argv(copy)``."""

    def build(art: dict[str, Path], tmp: Path) -> tuple[list[str], list[Path]]:
        source = _copy(art["dataset"], tmp, "dataset")
        if spoil is not None:
            spoil(source)
        return argv(source), [source]

    return build


def _train_on(
    policy_type: str,
    extra: tuple[str, ...] = (),
    dataset: str = "dataset",
    spoil_start: Callable[[Path], None] | None = None,
):
    """An lcla-train case (tiny widths) on a copy of the tiny recording, output to a fresh directory; with
    ``spoil_start``, a warm start (--init_from) from a spoiled copy of that type's checkpoint."""
    from tiny_checkpoints import TINY

    def build(art: dict[str, Path], tmp: Path) -> tuple[list[str], list[Path]]:
        source = _copy(art[dataset], tmp, "dataset")
        flags = [
            f"--policy.{k}=[{','.join(map(str, v))}]" if isinstance(v, list) else f"--policy.{k}={v}"
            for k, v in TINY.get(policy_type, {}).items()
        ]
        argv = [
            f"--policy.type={policy_type}",
            f"--policy.backbone={art['backbone']}",
            *flags,
            f"--dataset.root={source}",
            f"--output_dir={tmp / 'out'}",
            "--num_workers=0",
            "--cache=false",
            "--progress=false",
            *extra,
        ]
        watched = [source, tmp / "out"]
        if spoil_start is not None:
            start = _copy(art[policy_type], tmp, "start")
            spoil_start(start)
            argv += [f"--init_from={start}", "--allow_single_view=true"]
            watched.append(start)
        return argv, watched

    return build


def _spoil_episodes(main: Path) -> None:
    lines = (main / "episodes.jsonl").read_text().splitlines(keepends=True)
    (main / "episodes.jsonl").write_text("{not json\n" + "".join(lines))
    _edit_json(main / "results.json", lambda r: r.__setitem__("complete", False))


CASES = [
    Case(
        "eval-weights-truncated",
        "models.eval.evaluate",
        _eval_on("lclaa", lambda c: _truncate(c / "model.safetensors")),
        "model.safetensors: truncated: ",
    ),
    Case(
        "eval-stock-weights-truncated",
        "models.eval.evaluate",
        _eval_on("stock", lambda c: _truncate(c / "model.safetensors")),
        "model.safetensors: truncated: ",
    ),
    Case(
        "eval-expert-weights-truncated",
        "models.eval.evaluate",
        _eval_on("expert", lambda c: _truncate(c / "model.safetensors")),
        "model.safetensors: truncated: ",
    ),
    Case(
        "eval-config-latent-dim",
        "models.eval.evaluate",
        _eval_on("lclaa", lambda c: _edit_json(c / "config.json", lambda d: d.__setitem__("latent_dim", 999))),
        "config.json: policy.latent_dim: expected one of (512, 256, 128), found 999",
    ),
    Case(
        "eval-config-truncated",
        "models.eval.evaluate",
        _eval_on("lclaa", lambda c: (c / "config.json").write_text((c / "config.json").read_text()[:297])),
        "config.json: not valid JSON (",
    ),
    Case(
        "eval-config-unknown-type",
        "models.eval.evaluate",
        _eval_on("lclaa", lambda c: _edit_json(c / "config.json", lambda d: d.__setitem__("type", "nope"))),
        "config.json: type: expected lclaa, pela, lcbc or a stock LeRobot type (act, diffusion, ...), found 'nope'",
    ),
    Case("eval-second-policy-missing", "models.eval.evaluate", _eval_missing_second, "missing: no config.json"),
    Case(
        "eval-policy-given-twice",
        "models.eval.evaluate",
        _eval_on("lclaa", extra=("--policies=[expert,expert]",)),
        "policies: ['expert'] given more than once",
    ),
    Case(
        "eval-env-room-ignored",
        "models.eval.evaluate",
        _eval_on("lclaa", extra=("--env.room=room_b",)),
        "env.room: found 'room_b', which lcla-eval would ignore",
    ),
    Case(
        "eval-env-start-ignored",
        "models.eval.evaluate",
        _eval_on("lclaa", extra=("--env.start=random",)),
        "env.start: found 'random', which lcla-eval would ignore",
    ),
    Case(
        "eval-unknown-room",
        "models.eval.evaluate",
        _eval_on("lclaa", extra=("--rooms=[room_a,room_z]",)),
        "unknown room 'room_z'",
    ),
    Case(
        "eval-backbone-for-a-stock-policy",
        "models.eval.evaluate",
        _eval_on("stock", extra=("--policy.backbone=somewhere",)),
        "policy.backbone: ",
    ),
    Case(
        "eval-stock-processor-imports-a-class",
        "models.eval.evaluate",
        _eval_on(
            "stock", lambda c: _processor_step(c, {"class": "os.system", "config": {"command": f"touch {PWNED}"}})
        ),
        "policy_preprocessor.json: steps[0]: class 'os.system' is not a registered LeRobot processor step",
    ),
    Case(
        "eval-stock-processor-unregistered-name",
        "models.eval.evaluate",
        _eval_on("stock", lambda c: _processor_step(c, {"registry_name": "not_a_step", "config": {}})),
        "policy_preprocessor.json: steps[0]: registry_name 'not_a_step' is not a registered LeRobot processor step",
    ),
    Case(
        "eval-stock-processor-state-outside",
        "models.eval.evaluate",
        _eval_on(
            "stock",
            lambda c: _edit_json(
                c / "policy_postprocessor.json",
                lambda p: p["steps"][0].__setitem__("state_file", "../elsewhere.safetensors"),
            ),
        ),
        "policy_postprocessor.json: steps[0]: state_file '../elsewhere.safetensors'",
    ),
    Case("eval-output-holds-a-run", "models.eval.evaluate", _eval_again(), "holds an earlier run"),
    Case(
        "eval-resume-other-settings",
        "models.eval.evaluate",
        _eval_again(extra=("--resume=true", "--seed=1")),
        "eval_config.json: seed: the run to resume has 10000",
    ),
    Case(
        "eval-resume-corrupt-episode-line",
        "models.eval.evaluate",
        _eval_again(_spoil_episodes, extra=("--resume=true",)),
        "episodes.jsonl: line 1 is not valid JSON",
    ),
    Case(
        "card-weights-truncated",
        "hub_cards.cli",
        _card_on("pela", lambda c: _truncate(c / "model.safetensors")),
        "model.safetensors: truncated: ",
    ),
    Case(
        "card-eval-json-incomplete",
        "hub_cards.cli",
        _card_on("pela", results=_incomplete_results),
        "complete: false; expected true",
    ),
    Case(
        "card-eval-json-of-another-checkpoint",
        "hub_cards.cli",
        _card_eval_other_checkpoint,
        "eval_json: no row for policy 'pela'",
    ),
    Case(
        "card-dataset-data-truncated",
        "hub_cards.cli",
        _on_dataset(lambda d: ["dataset", f"--root={d}"], lambda d: _truncate(_first_data_file(d))),
        "file-000.parquet: not a readable parquet file",
        verb="card dataset",
    ),
    Case(
        "dataset-check-data-truncated",
        "lcla_data.dataset_cli",
        _on_dataset(lambda d: ["check", f"--root={d}"], lambda d: _truncate(_first_data_file(d))),
        "file-000.parquet: not a readable parquet file",
        verb="dataset",
    ),
    Case("train-dataset-not-augmented", "models.train", _train_on("lcbc"), "run lcla-augment", verb="train"),
    Case(
        "train-policy-field-of-another-type",
        "models.train",
        _train_on("pela", ("--policy.num_heads=2",)),
        "not valid for policy type 'pela'",
        verb="train",
    ),
    Case(
        "train-init-from-config-truncated",
        "models.train",
        _train_on("pela", spoil_start=lambda c: _truncate(c / "config.json")),
        "config.json",
        verb="train",
    ),
    Case(
        "train-init-from-weights-truncated",
        "models.train",
        _train_on("pela", spoil_start=lambda c: _truncate(c / "model.safetensors")),
        "model.safetensors: truncated",
        verb="train",
    ),
    Case(
        "room-negative-seed",
        "recorders.sim.room_cli",
        lambda art, tmp: (["--seed", "-1", f"--output={tmp / 'rooms'}"], [tmp / "rooms"]),
        "seed: found -1; expected a non-negative integer",
        verb="room",
    ),
]


def _snapshot(paths: list[Path]) -> dict[str, str | None]:
    """sha256 of every file under ``paths`` (None for a path that does not exist)."""
    out: dict[str, str | None] = {}
    for path in paths:
        files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
        out[str(path)] = None if not path.exists() else "dir"
        out.update({str(f): hashlib.sha256(f.read_bytes()).hexdigest() for f in files if f.exists()})
    return out


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_a_bad_input_ends_in_one_line_and_changes_nothing(case, artefacts, tmp_path):
    import importlib

    argv, watched = case.build(artefacts, tmp_path)
    before = _snapshot(watched)
    with pytest.raises(SystemExit) as exc:
        importlib.import_module(case.main).main(argv)
    message = exc.value.code
    assert isinstance(message, str), f"exit code {message!r}, expected 1 with a message"  # SystemExit(str): code 1
    verb = "card policy" if case.main == "hub_cards.cli" and case.verb == "eval" else case.verb
    assert message.startswith(f"lcla-{verb}: error: ") and "\n" not in message, message
    assert case.fragment in message, message
    assert len(message.replace(str(tmp_path), "")) < 400, message  # one short line, even for a long path
    assert _snapshot(watched) == before
    assert not any(tmp_path.rglob(PWNED))
