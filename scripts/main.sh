#!/usr/bin/env bash
# The main job on a fresh machine: sets up .venv, builds the package, runs the
# paper's simulations (Figs. 6, 7, 11, 16, 17) with a report and plots in
# runs/demo/, then a short PPO training of a valve gait policy for the straight
# task (training/configs/straight_short.yaml, about a minute or two) and the
# evaluation of that policy, the committed one (training/policies/straight/)
# and both baselines (the open-loop square-wave gait and the heading
# controller) on 50 held-out randomised snakes: runs/main/report.md and plots.
# Each phase is announced and timed (scripts/common.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
# shellcheck source=scripts/common.sh
. scripts/common.sh

setup "rl,plot"
phase "the paper's simulations: runs/demo" python -m softsnake.demo --out runs/demo "$@"
phase "PPO training (straight_short.yaml): runs/main/train" \
    python -m training.train --config training/configs/straight_short.yaml --out runs/main/train
phase "evaluation on 50 held-out snakes: runs/main" \
    python -m training.evaluate \
    --policy runs/main/train/model.zip \
    --policy training/policies/straight/model.zip \
    --policy open-loop --policy heading-controller \
    --task straight --episodes 50 --seed 12345 \
    --run-dir runs/main/train --out runs/main
echo "wrote runs/demo/report.md and runs/main/report.md"
