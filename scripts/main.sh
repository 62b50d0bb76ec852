#!/usr/bin/env bash
# The main job on a fresh machine: sets up .venv, builds the package, and runs
# the paper's simulations (Figs. 6, 7, 11, 16, 17) with a report and plots in
# runs/demo/. (The PPO training of the gait policy joins this job when the RL
# environment lands.)
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
# shellcheck disable=SC1091
. .venv/bin/activate
python -m pip install -q --upgrade pip
python -m pip install -q -e ".[plot]"
python -m softsnake.demo --out runs/demo "$@"
