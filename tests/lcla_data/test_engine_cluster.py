"""The cluster executors of the engine (``lcla_data.engine``), as far as one machine allows: ``--executor.dry_run``
writes the Slurm job scripts (a job array of the shards, a publish job after it) and the Ray task spec, whose
contents are checked here; the Slurm scripts are then run as Slurm would run them (``SLURM_ARRAY_TASK_ID`` per
array task, ``srun`` and ``scontrol`` stood in for by two-line scripts) and publish the dataset."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import dill
import pytest

from lcla_data.engine import ExecutorConfig, RayConfig, SlurmConfig

REPO = Path(__file__).resolve().parents[2]


def _slurm_dry_run(tmp_path: Path, tiny_record_config, shards: int = 3) -> tuple[Path, Path]:
    from recorders.record import record_dataset

    executor = ExecutorConfig(
        type="slurm",
        dry_run=True,
        cpus_per_task=2,
        mem_per_cpu_gb=3,
        slurm=SlurmConfig(partition="debug", time="00:30:00", sbatch_args={"account": "lab"}),
    )
    root = tmp_path / "ds"
    cfg = tiny_record_config(root, num_workers=shards, num_frames=20 * shards, executor=executor)
    assert record_dataset(cfg) == root.resolve()
    assert not root.exists()  # a dry run submits nothing, so nothing is published
    return root, tmp_path / "ds.engine"


def test_a_slurm_dry_run_writes_the_shards_job_array_and_a_publish_job_after_it(tmp_path, tiny_record_config):
    root, logs = _slurm_dry_run(tmp_path, tiny_record_config)
    array = (logs / "launch_script.slurm").read_text()
    for line in (
        "#SBATCH --partition=debug",
        "#SBATCH --array=0-2",
        "#SBATCH --cpus-per-task=2",
        "#SBATCH --mem-per-cpu=3G",
        "#SBATCH --time=00:30:00",
        "#SBATCH --job-name=lcla-record",
        "#SBATCH --account=lab",
        "#SBATCH --requeue",
        f"srun  -l -n 1 launch_pickled_pipeline {logs / 'executor.pik'}",
    ):
        assert line in array, f"{line!r} not in\n{array}"
    assert f"source {Path(sys.prefix) / 'bin' / 'activate'}" in array  # this interpreter's venv
    publish = (logs / "finish" / "launch_script.slurm").read_text()
    assert "#SBATCH --job-name=lcla-record-finish" in publish and "#SBATCH --array=0-0" in publish
    submitted = [p.read_text() for p in sorted((logs / "dry_run").glob("job-*.slurm"))]
    assert len(submitted) == 4  # the array, the publish job, and datatrove's stats merge after each
    assert submitted[0].split("\n", 1)[1] == array  # what sbatch would have been given
    finishing = [s for s in submitted if "--job-name=lcla-record-finish" in s and "launch_pickled_pipeline" in s]
    assert len(finishing) == 1 and "--dependency=afterok:dry-run-1" in finishing[0].splitlines()[0]
    assert json.loads((logs / "ranks_to_run.json").read_text()) == [0, 1, 2]

    with open(logs / "executor.pik", "rb") as f:
        executor = dill.load(f)
    task = executor.pipeline[0].task
    assert type(task).__name__ == "RecordShards" and task.targets == [20, 20, 20]
    assert task.cfg.root == root.resolve() and executor.world_size == 3
    with open(logs / "finish" / "executor.pik", "rb") as f:
        assert type(dill.load(f).pipeline[0].task.finish).__name__ == "PublishRecording"


def test_a_ray_dry_run_writes_the_task_spec(tmp_path, tiny_record_config):
    from recorders.record import record_dataset

    executor = ExecutorConfig(
        type="ray",
        dry_run=True,
        cpus_per_task=2,
        mem_per_cpu_gb=3,
        workers=8,
        ray=RayConfig(address="ray://head:10001", resources={"mujoco": 1.0}, time_s=3600),
    )
    root = tmp_path / "ds"
    record_dataset(tiny_record_config(root, num_workers=4, num_frames=80, executor=executor))
    spec = json.loads((tmp_path / "ds.engine" / "ray_task_spec.json").read_text())
    assert spec["address"] == "ray://head:10001" and spec["tasks"] == 4 and spec["workers"] == 8
    assert spec["remote_options"] == {"num_cpus": 2, "num_gpus": 0, "memory": 6 * 1024**3, "resources": {"mujoco": 1.0}}
    assert spec["ranks_to_run"] == [0, 1, 2, 3] and spec["time_s"] == 3600
    with open(tmp_path / "ds.engine" / "executor.pik", "rb") as f:
        executor = dill.load(f)
    assert executor.world_size == 4 and executor.cpus_per_task == 2
    assert executor.ray_remote_kwargs == {"resources": {"mujoco": 1.0}}


def test_executor_flags_parse_on_the_command_line():
    from lcla_data.cli import parse_config
    from recorders.record import RecordConfig

    cfg = parse_config(
        "record",
        RecordConfig,
        [
            "--executor.type=slurm",
            "--executor.slurm.partition=gpu",
            "--executor.tasks=64",
            "--executor.pin=true",
            '--executor.slurm.sbatch_args={"account": "lab"}',
        ],
    )
    assert (cfg.executor.type, cfg.executor.slurm.partition, cfg.executor.tasks) == ("slurm", "gpu", 64)
    assert cfg.executor.slurm.sbatch_args == {"account": "lab"} and cfg.resolved().num_workers == 64
    with pytest.raises(SystemExit):
        parse_config("record", RecordConfig, ["--executor.type=kubernetes"])


@pytest.mark.slow
@pytest.mark.e2e
def test_the_slurm_scripts_run_as_slurm_runs_them_record_the_shards_and_publish(tmp_path, tiny_record_config):
    from lcla_data.dataset import open_dataset

    root, logs = _slurm_dry_run(tmp_path, tiny_record_config, shards=2)
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "scontrol").write_text("#!/bin/sh\necho localhost\n")  # `scontrol show hostnames $SLURM_NODELIST`
    (bin_dir / "srun").write_text(
        '#!/bin/sh\nwhile [ "${1#-}" != "$1" ]; do [ "$1" = -n ] && shift; shift; done\nexec "$@"\n'
    )  # srun -l -n 1 CMD: run CMD
    for tool in ("scontrol", "srun"):
        (bin_dir / tool).chmod(0o755)
    env = {
        **os.environ,
        "PATH": f"{bin_dir}:{os.environ['PATH']}",
        "PYTHONPATH": str(REPO),
        "MUJOCO_GL": "egl",
        "HF_HUB_OFFLINE": "1",
        "SLURM_NODELIST": "localhost",
        "SLURM_JOB_ID": "1",
    }
    env["PATH"] = f"{bin_dir}:{Path(sys.executable).parent}:{os.environ['PATH']}"
    for script, task in (
        (logs / "launch_script.slurm", 0),
        (logs / "launch_script.slurm", 1),
        (logs / "finish" / "launch_script.slurm", 0),
    ):
        out = subprocess.run(
            ["bash", str(script)],
            env={**env, "SLURM_ARRAY_TASK_ID": str(task)},
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert out.returncode == 0, out.stderr[-3000:]
    ds = open_dataset(root)
    assert ds.num_episodes == 2 and len(ds) == 40
    assert not root.with_name("ds.partial").exists()
    assert (logs / "completions" / "00000").is_file() and (logs / "completions" / "00001").is_file()
