#!/usr/bin/env bash
# Every report that runs the shipped `net`, regenerated after its checkpoint was replaced
# (scripts/release_checkpoint.py; docs/network.md "The shipped net"). In order:
#   the sigma calibration for the new bytes (net.sigma-calibration.json), the pinned-accuracy fixture,
#   the evaluation of the paper's test split (docs/benchmarks/accuracy-vs-time.*) and of the extended set's
#   (docs/benchmarks/extended/), both again with net in bfloat16 on a CPU that has it natively
#   (docs/benchmarks/net-bfloat16/), the four
#   field azimuths (docs/benchmarks/azimuth.*), the rendered bench's
#   spacing (docs/benchmarks/spacing*), ONNX parity and throughput of net and net-paper in one session
#   (docs/benchmarks/onnx-throughput.*, with net's rate against net-paper's interleaved in one process, and
#   onnx-net-paper/), and the diagnostics docs/network.md quotes
#   (tail, start, symmetry, prior error), whose printed tables are kept in LOG_DIR.
# Usage: scripts/net_reports.sh [LOG_DIR]      (default out/net-reports; about 30 min on 2 quiet cores)
# Needs data/ds50k, data/ds-ext150k (the commands in README.md "The synthetic data set") and data/azimuth
# (made by bench_azimuth.py when absent). Run it on a quiet machine: the reports record throughput.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
. scripts/setup.sh
logs="${1:-out/net-reports}"
for d in data/ds50k data/ds-ext150k; do
    [ -f "$d/manifest.json" ] || { echo "net_reports: $d/manifest.json missing; make the data set first (README.md, The synthetic data set)" >&2; exit 2; }
done
mkdir -p "$logs"
ck=estimator/net/checkpoints/net.pt
step() {   # step NAME COMMAND...: run it, keep its output in LOG_DIR/NAME.log, stop on failure
    local name="$1"; shift
    echo "== $name: $*"
    "$@" 2>&1 | tee "$logs/$name.log"
}
step calibrate python scripts/net_calibrate_sigma.py --checkpoint "$ck" --overwrite
step pin python scripts/pin_checkpoints.py
step evaluate doublespot evaluate --data data/ds50k --split test --threads 2 --seed 0 --out docs/benchmarks
step evaluate-extended doublespot evaluate --data data/ds-ext150k --split test \
    --estimators net,net-notoken,cog,atcog,windowed,gfit,atcog-mc,net-paper --threads 2 --sensitivity-n 500 \
    --conditions-n 0 --seed 0 --out docs/benchmarks/extended
# net with precision="bfloat16" (NetPredictor): its accuracy on both test sets beside net-paper's float32 run,
# on a CPU with native bfloat16 only (AVX512-BF16 or AMX), where NetPredictor refuses it otherwise
bf16=$(python -c "import torch; from estimator.net.predict import native_bfloat16; print(int(native_bfloat16(torch.device('cpu'))))")
if [ "$bf16" = 1 ]; then
step evaluate-bfloat16 doublespot evaluate --data data/ds50k --split test --estimators net,net-paper \
    --set net.precision=bfloat16 --threads 2 --sensitivity-n 500 --conditions-n 0 --seed 0 --no-figures \
    --out docs/benchmarks/net-bfloat16
step evaluate-bfloat16-extended doublespot evaluate --data data/ds-ext150k --split test --estimators net \
    --set net.precision=bfloat16 --threads 2 --sensitivity-n 500 --conditions-n 0 --seed 0 --no-figures \
    --out docs/benchmarks/net-bfloat16/extended
else
    echo "== evaluate-bfloat16: skipped, this CPU has no native bfloat16 (docs/benchmarks/net-bfloat16/ keeps the last run's)"
fi
step azimuth python scripts/bench_azimuth.py
step spacing doublespot spacing --quiet
step onnx-net python scripts/bench_onnx.py --checkpoint "$ck" --baseline estimator/net/checkpoints/net-paper.pt
step onnx-net-paper python scripts/bench_onnx.py --checkpoint estimator/net/checkpoints/net-paper.pt \
    --out docs/benchmarks/onnx-net-paper
step tail-bright python scripts/net_tail_check.py --compare mle
step tail-faint python scripts/net_tail_check.py --data data/ds50k --snr-min 5 --snr-max 10 --compare mle,net-paper,atcog-mc
step start python scripts/net_start_check.py
step symmetry python scripts/net_symmetry_check.py
step prior-error python scripts/prior_error_check.py
python scripts/evaluation_table.py --write
echo "net_reports: reports regenerated; the diagnostics' tables are in $logs/"
