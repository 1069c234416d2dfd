#!/usr/bin/env bash
# GPU check before a paper-scale run (docs/reproducing.md, "1. Check the GPU"): a few minutes, no download.
#   scripts/gpu_check.sh                                   # CUDA, SigLIP2-base-sized model, outputs/gpu_check/
#   scripts/gpu_check.sh --output_dir=/data/gpu_check      # elsewhere
#   scripts/gpu_check.sh --device=cpu --size=tiny --record_frames=60 --batch_sizes='[1,4]' --train_frames=4
#                                                          # the same steps on a CPU, tiny (tests/scripts/test_gpu_check.py)
# Every flag is a field of GpuCheckConfig in scripts/gpu_check.py; it writes gpu_check.json and gpu_check.md.
# PYTHON picks the interpreter (default: python3 on PATH, e.g. the project's activated venv).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
export MUJOCO_GL="${MUJOCO_GL:-egl}" PYOPENGL_PLATFORM="${PYOPENGL_PLATFORM:-egl}" HF_HUB_OFFLINE="${HF_HUB_OFFLINE:-1}"
exec "${PYTHON:-python3}" "$here/gpu_check.py" "$@"
