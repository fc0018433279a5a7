#!/usr/bin/env bash
# Accuracy versus time of every estimator on the 7,500-spot test split (docs/evaluation.md):
# writes docs/benchmarks/accuracy-vs-time.{json,md} and docs/benchmarks/accuracy-vs-time-*.png.
# Usage: scripts/evaluate.sh [DATA_DIR] [extra `doublespot evaluate` arguments, e.g. --quick]
# Makes the 50,000-sample data set first (scripts/dataset_summary.sh) when DATA_DIR has none.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
. scripts/setup.sh
data="${1:-data/ds50k}"
shift || true
[ -f "$data/manifest.json" ] || scripts/dataset_summary.sh "$data"
doublespot evaluate --data "$data" --split test --out docs/benchmarks "$@"
