#!/usr/bin/env bash
# The issue-8 acceptance table for one expert checkpoint: Room A and Room B, fixed and random starts, and
# held-out procedural rooms (seeds >= 1_000_000, never trained on), on seeds 70_000 + i (never used in training).
#   scripts/expert_acceptance.sh CHECKPOINT OUT_DIR [EPISODES_PER_GOAL] [PROCEDURAL_ROOMS] [PROCEDURAL_EPISODES]
set -euo pipefail
ckpt=$1; out=$2; n=${3:-30}; rooms=${4:-200}; pn=${5:-$n}
py=${PYTHON:-python}
# the checkpoint's observation-defining env fields (physics, clip_obstacle_features, obstacle_order, ...; the
# evaluation refuses an env that differs from them); PHYSICS="..." replaces these flags
physics=${PHYSICS:-$($py -c 'import sys; from recorders.expert.checkpoint import observation_env_flags as f
print(f(sys.argv[1]))' "$ckpt")}
mkdir -p "$out"
for room in room_a room_b; do
  for start in fixed random; do
    $py -m recorders.expert.evaluate --checkpoint "$ckpt" --env.room "$room" --env.start "$start" \
      --env.domain_randomization false $physics --episodes_per_goal "$n" --seed 70000 --progress false \
      --output "$out/${room}_${start}.json"
  done
done
$py -m recorders.expert.evaluate --checkpoint "$ckpt" --env.start random --env.domain_randomization false $physics \
  --procedural_rooms "$rooms" --episodes_per_goal "$pn" --seed 70000 --progress false --output "$out/procedural_random.json"
