#!/usr/bin/env bash
# Generate the paper's 50,000-sample data set and keep its summary (sizes, energy in window, SNR,
# photon counts, CoG bias RMSE, generation time) in docs/benchmarks/dataset-50k-summary.json.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
. scripts/setup.sh
out="${1:-data/ds50k}"
doublespot dataset --n 50000 --seed 0 --out "$out"
python - "$out" <<'PY'
import json, os, platform, sys
s = json.load(open(os.path.join(sys.argv[1], "summary.json")))
s["machine"] = {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
                "load_average": os.getloadavg()}
s["command"] = "scripts/dataset_summary.sh"
json.dump(s, open("docs/benchmarks/dataset-50k-summary.json", "w"), indent=2, sort_keys=True)
PY
echo "wrote docs/benchmarks/dataset-50k-summary.json"
