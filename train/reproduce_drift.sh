#!/usr/bin/env bash
# Reproduce the README's "learning that beats NSB" results (issue 14): on the drift variants of
# rigid formation and circular formation (holonomic discs, a 0.05 m/s current of a direction drawn
# per episode), train from train/configs/ (seed 0) PPO as a residual projected into the null space
# of the obstacle level, PPO unprojected, PPO from scratch and SAC (null-projected), two runs at a
# time, then evaluate every run beside NSB, NSB on the ideal variant and the scripted
# counter-current rule on 30 test seeds training never used.
#   PY=.venv/bin/python bash train/reproduce_drift.sh     (about 2 h on 2 cores; runs/ and results/)
set -euo pipefail
PY=${PY:-python}
SEEDS=${SEEDS:-100000-100029}
export SDL_VIDEODRIVER=dummy MPLBACKEND=Agg
mkdir -p runs
for M in rigid circular; do
  for pair in "ppo_null ppo_none" "ppo_scratch sac_null"; do
    for R in $pair; do
      $PY train/ppo_residual.py --config "train/configs/${M}_drift_$R.json" --no-progress \
          > "runs/${M}_drift_$R.log" 2>&1 &
    done
    wait
  done
done
for M in rigid circular; do
  IDEAL=open; [ "$M" = circular ] && IDEAL=switching
  $PY train/evaluate.py --model "runs/${M}_drift_ppo_null/model.zip" \
      --model "runs/${M}_drift_ppo_none/model.zip" --model "runs/${M}_drift_ppo_scratch/model.zip" \
      --model "runs/${M}_drift_sac_null/model.zip" --methods nsb,zero_residual --ideal "$IDEAL" \
      --rules counter_current --seeds "$SEEDS" --out "results/${M}_drift" --no-progress
done
