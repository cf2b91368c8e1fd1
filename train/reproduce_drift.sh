#!/usr/bin/env bash
# Reproduce the README's "learning that beats NSB" results (issue 14): on the drift variants
# (holonomic discs in a 0.05 m/s current of a direction drawn per episode) of rigid formation and
# barycenter-variance, train from train/configs/ (seed 0) PPO as a residual projected into the
# null space of the obstacle level, PPO unprojected, PPO from scratch and (rigid formation) SAC,
# two runs at a time, plus the circular formation's null-projected PPO run (the case that fails);
# then evaluate every run beside NSB, NSB on the ideal variant and the scripted counter-current
# rule on 30 test seeds training never used.
#   PY=.venv/bin/python bash train/reproduce_drift.sh    (about 2.5 h on 2 cores; runs/, results/)
set -euo pipefail
PY=${PY:-python}
SEEDS=${SEEDS:-100000-100029}
export SDL_VIDEODRIVER=dummy MPLBACKEND=Agg
mkdir -p runs
train() { $PY train/ppo_residual.py --config "train/configs/$1.json" --no-progress > "runs/$1.log" 2>&1; }
for pair in "rigid_drift_ppo_null rigid_drift_ppo_none" "rigid_drift_ppo_scratch rigid_drift_sac_null" \
            "barycenter_drift_ppo_null barycenter_drift_ppo_none" \
            "barycenter_drift_ppo_scratch circular_drift_ppo_null"; do
  for run in $pair; do train "$run" & done
  wait
done
models() { for r in "$@"; do printf -- "--model runs/%s/model.zip " "$r"; done; }
# shellcheck disable=SC2046
$PY train/evaluate.py $(models rigid_drift_ppo_null rigid_drift_ppo_none rigid_drift_ppo_scratch rigid_drift_sac_null) \
    --methods nsb,zero_residual --ideal open --rules counter_current --seeds "$SEEDS" \
    --out results/rigid_drift --no-progress
# shellcheck disable=SC2046
$PY train/evaluate.py $(models barycenter_drift_ppo_null barycenter_drift_ppo_none barycenter_drift_ppo_scratch) \
    --methods nsb,zero_residual --ideal fixed --rules counter_current --seeds "$SEEDS" \
    --out results/barycenter_drift --no-progress
$PY train/evaluate.py --model runs/circular_drift_ppo_null/model.zip --methods nsb,zero_residual \
    --ideal switching --rules counter_current --seeds "$SEEDS" --out results/circular_drift_swaps_w5 \
    --no-progress --no-video
for m in rigid barycenter; do $PY train/summarize.py "results/${m}_drift/results.csv"; done
