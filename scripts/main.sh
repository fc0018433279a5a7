#!/usr/bin/env bash
# The main job: set up (idempotent), generate a small synthetic data set and print its summary, then run
# the wedge bench end to end (render short sequences of both scenes, detect the spots, estimate with
# every available estimator and print the spacing tables; the simulated double-spot test beside them).
# Outputs go to out/main/ (figures and spacing.json). About a minute on two cores.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
. scripts/setup.sh
doublespot dataset --n 5000 --seed 0 --out out/main/dataset-5k --no-progress
doublespot spacing --quick --out out/main --work out/main/campaigns --quiet
