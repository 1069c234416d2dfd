#!/usr/bin/env bash
# Creates or updates .venv with Python 3.12 and installs lcla into it.
# Idempotent: a stamp file records the hash of both pyproject.toml files, so a second run with nothing changed
# returns in well under a second.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}

# System packages: MuJoCo's headless EGL rendering (Mesa's llvmpipe on a CPU machine), and FFmpeg's
# shared libraries for torchcodec (LeRobot's video decoder; without them it falls back to PyAV) and
# the ffmpeg binary Rerun's viewer uses to play H.264.
APT_PACKAGES="libegl1 libegl-mesa0 libgl1-mesa-dri libgl1 ffmpeg"
missing=""
for pkg in $APT_PACKAGES; do
  dpkg -s "$pkg" >/dev/null 2>&1 || missing="$missing $pkg"
done
if [ -n "$missing" ]; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null; then
    echo "[bootstrap] installing system packages:$missing"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $missing
  else
    echo "[bootstrap] missing system packages:$missing" >&2
    echo "[bootstrap] install them (e.g. 'sudo apt-get install$missing') and run again." >&2
    exit 1
  fi
fi

# Python 3.12: lerobot 0.6 requires it. Try PATH, then pyenv's versions.
find_python() {
  for cand in "${PYTHON312:-}" python3.12 "$(pyenv root 2>/dev/null)"/versions/3.12*/bin/python3.12 \
              /root/.pyenv/versions/3.12*/bin/python3.12 /usr/bin/python3.12 /usr/local/bin/python3.12; do
    [ -n "$cand" ] || continue
    if "$cand" -c 'import sys; assert sys.version_info[:2] == (3, 12)' >/dev/null 2>&1; then
      echo "$cand"; return 0
    fi
  done
  return 1
}

if [ ! -x "$VENV/bin/python" ]; then
  PY=$(find_python) || { echo "[bootstrap] Python 3.12 not found; set PYTHON312=/path/to/python3.12" >&2; exit 1; }
  echo "[bootstrap] creating $VENV with $PY"
  "$PY" -m venv "$VENV"
  "$VENV/bin/python" -m pip install -q --upgrade pip
fi

# The stamp covers both pyprojects: lcla's and the LeRobot plugin shim's (lerobot_policy_lcla/, which
# lets `lerobot-train --policy.type=lclaa` and `lerobot-eval` find lcla's policies with no extra flag).
want=$(cat pyproject.toml lerobot_policy_lcla/pyproject.toml | sha256sum | cut -d' ' -f1)
have=$(cat "$VENV/.stamp-install" 2>/dev/null || true)
if [ "$want" != "$have" ]; then
  echo "[bootstrap] installing lcla, its dependencies and the LeRobot plugin shim into $VENV (first time: a few minutes)"
  "$VENV/bin/python" -m pip install -q -e '.[test,dev]' -e ./lerobot_policy_lcla
  echo "$want" > "$VENV/.stamp-install"
fi
