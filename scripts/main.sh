#!/usr/bin/env bash
# The main job: set up (idempotent), then generate a small synthetic data set and print its summary.
# Extra arguments go to `doublespot dataset` (e.g. --n 50000 for the paper's full set).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
. scripts/setup.sh
doublespot dataset --n 5000 --seed 0 --out out/dataset-5k "$@"
