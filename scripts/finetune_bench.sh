#!/usr/bin/env bash
# Fine-tune the shipped network on windows cut from rendered bench frames and compare the bench's spacing
# SD and RMSE before and after (docs/finetune.md). Not run by the tests.
# Usage: scripts/finetune_bench.sh [TRAIN_FRAMES per scene (default 1000)] [EVAL_FRAMES per scene (default: the
#        scenes' full sequences)] [extra `doublespot train` arguments, e.g. --max-minutes 60 --device cuda]
# 1. training campaigns of both scenes with seeds other than the evaluation sequences' (the scenes' own
#    sequence.seed), so no training frame is an evaluation frame;
# 2. doublespot dataset-from-campaign: detected windows in photo-electrons, labels from the truth, split by frame;
# 3. doublespot train --init estimator/net/checkpoints/net-paper.pt (weights and normalisation of the shipped run)
#    --no-dropout at lr 1e-5 (docs/finetune.md says why);
# 4. the evaluation sequences with `doublespot spacing` (the shipped network, "before"), then the fine-tuned
#    network on the same frames with the same perturbed-1% priors ("after", `--option net.checkpoint=...`);
# 5. scripts/finetune_report.py: docs/benchmarks/finetune-bench.{json,md}.
# Outputs in out/finetune/: train-*/ (campaigns), dataset/, run/ (checkpoints, log, curves), before/spacing.json,
# after/spacing.json; the evaluation campaigns in out/spacing/<scene name> (shared with `doublespot spacing`).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
. scripts/setup.sh
train_frames="${1:-1000}"
eval_frames="${2:-}"
shift 2 || shift $# || true
work=out/finetune
eval_work=out/spacing   # where `doublespot spacing` renders the scenes' sequences by default: rendered once for both
init=estimator/net/checkpoints/net-paper.pt
scenes=(scenes/wedge-49px.toml scenes/wedge-115px.toml)
train_seeds=(49001 115001)
[ -f "$init" ] || { echo "no $init: train the network first (docs/network.md)" >&2; exit 1; }

campaigns=()
for k in 0 1; do
    name=$(basename "${scenes[$k]}" .toml)
    eval_seed=$(sed -n 's/^seed *= *\([0-9]*\).*/\1/p' "${scenes[$k]}")
    [ "${train_seeds[$k]}" != "$eval_seed" ] || { echo "training seed equals $name's evaluation seed" >&2; exit 1; }
    doublespot render "${scenes[$k]}" --frames "$train_frames" --out "$work/train-$name" \
        --set "sequence.seed=${train_seeds[$k]}" --workers 2 --quiet
    campaigns+=("$work/train-$name")
done

[ -f "$work/dataset/manifest.json" ] || doublespot dataset-from-campaign "${campaigns[@]}" --out "$work/dataset" \
    --val-fraction 0.15 --test-fraction 0.15 --seed 0 --no-progress

resume=()
[ -f "$work/run/last.pt" ] && resume=(--resume)
doublespot train --data "$work/dataset" --out "$work/run" --init "$init" --epochs 10 --lr 1e-5 \
    --warmup-epochs 1 --patience 4 --no-dropout --threads 2 --no-progress "${resume[@]}" "$@"

frames=()
[ -n "$eval_frames" ] && frames=(--frames "$eval_frames")
doublespot spacing "${scenes[@]}" "${frames[@]}" --estimators cog,gfit,mle,net --work "$eval_work" \
    --out "$work/before" --no-figures --quiet

# "After": the fine-tuned checkpoint on the same frames (the campaigns in $eval_work are resumed, not
# re-rendered) with the same perturbed-1% priors (the prior generator depends on --seed and the scene's
# position only), so both networks see the same windows.
doublespot spacing "${scenes[@]}" "${frames[@]}" --estimators net --work "$eval_work" \
    --option "net.checkpoint=$work/run/best.pt" --out "$work/after" --no-figures --quiet

python scripts/finetune_report.py "$work" --out docs/benchmarks
