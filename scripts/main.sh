#!/usr/bin/env bash
# The main job on a fresh machine: sets up .venv, builds the package, runs the
# paper's simulations (Figs. 6, 7, 11, 16, 17) with a report and plots in
# runs/demo/, then a short PPO training of a valve gait policy for the straight
# task (training/configs/straight_short.yaml, about a minute or two) and the
# evaluation of that policy, the committed one (training/policies/straight/)
# and both baselines (the open-loop square-wave gait and the heading
# controller) on 50 held-out randomised snakes: runs/main/report.md and plots.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
# shellcheck disable=SC1091
. .venv/bin/activate
python -m pip install -q --upgrade pip
python -m pip install -q -e ".[rl,plot]"
python -m softsnake.demo --out runs/demo "$@"
python -m training.train --config training/configs/straight_short.yaml --out runs/main/train
python -m training.evaluate \
    --policy runs/main/train/model.zip \
    --policy training/policies/straight/model.zip \
    --policy open-loop --policy heading-controller \
    --task straight --episodes 50 --seed 12345 \
    --run-dir runs/main/train --out runs/main
echo "wrote runs/demo/report.md and runs/main/report.md"
