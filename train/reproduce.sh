#!/usr/bin/env bash
# Reproduce the README's residual-learning results: for the hard variants of rigid formation and
# escort, train PPO (one policy shared by the robots) as a null-projected residual, an unprojected
# residual and from scratch with the same budget, three runs at a time, then evaluate all of them
# against NSB, the layered and motor-schema baselines and the zero residual on the same seeds.
#   PY=.venv/bin/python bash train/reproduce.sh        (about 1.5 h on 2 cores)
set -euo pipefail
PY=${PY:-python}
STEPS=${STEPS:-2000000}       # agent steps per run (robots x env steps)
EPISODES=${EPISODES:-30}
export SDL_VIDEODRIVER=dummy MPLBACKEND=Agg
COMMON="--variant hard --multiagent --n-envs 2 --n-steps 512 --batch-size 1024 --n-epochs 5
        --learning-rate 1e-4 --gamma 0.98 --clip-range 0.1 --target-kl 0.02 --timesteps $STEPS
        --eval-freq 200000 --eval-episodes 12 --checkpoint-freq 500000 --no-progress"
# Rigid formation runs on the thesis' literal obstacle rule (one closest obstacle per robot, active
# only inside d): the supervisor these results were measured with. The mission's default supervisor
# (two braking levels) removes the NSB expert's contacts on hard rigid formation, leaving the
# residual less to learn; its residual results have not been measured.
LITERAL='{"obstacle_levels": 1, "braking": false, "activation_range": null, "obstacle_activation_range": null}'
for ENV in Escort RigidFormation; do
  ID="nsb_gym/$ENV-v0"
  KW='{}'
  if [ "$ENV" = RigidFormation ]; then KW=$LITERAL; fi
  $PY train/ppo_residual.py --env "$ID" --env-kwargs "$KW" $COMMON --log-std-init -3 --project null --out "runs/$ENV-null" > "runs/$ENV-null.log" 2>&1 &
  $PY train/ppo_residual.py --env "$ID" --env-kwargs "$KW" $COMMON --log-std-init -3 --project none --out "runs/$ENV-none" > "runs/$ENV-none.log" 2>&1 &
  $PY train/ppo_residual.py --env "$ID" --env-kwargs "$KW" $COMMON --no-residual --out "runs/$ENV-scratch" > "runs/$ENV-scratch.log" 2>&1 &
  wait
  # final models, then the checkpoints selected on the fixed validation seeds (10000...)
  $PY train/evaluate.py --env "$ID" --model "runs/$ENV-null/model.zip" --model "runs/$ENV-none/model.zip" \
      --model "runs/$ENV-scratch/model.zip" --episodes "$EPISODES" --out "results/$ENV" --no-progress
  $PY train/evaluate.py --env "$ID" --model "runs/$ENV-null/eval/best_model.zip" \
      --model "runs/$ENV-none/eval/best_model.zip" --model "runs/$ENV-scratch/eval/best_model.zip" \
      --episodes "$EPISODES" --out "results/$ENV-best" --no-progress
done
