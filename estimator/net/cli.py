"""``doublespot train``: train the aberration-conditioned network on a data set folder."""
from __future__ import annotations

import argparse
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, help="data set folder (manifest.json + {split}-NNN.npz)")
    parser.add_argument("--out", required=True, help="run folder: last.pt, best.pt, train_log.jsonl, curves.png")
    parser.add_argument("--epochs", type=int, default=20, help="epochs (default 20)")
    parser.add_argument("--batch", type=int, default=128, help="batch size (default 128)")
    parser.add_argument("--lr", type=float, default=5e-4, help="peak learning rate after warm-up (default 5e-4)")
    parser.add_argument("--warmup-epochs", type=float, default=1.0, help="linear warm-up length (default 1)")
    parser.add_argument("--patience", type=int, default=5, help="early-stopping patience in epochs (default 5)")
    parser.add_argument("--condition-noise", type=float, default=0.05,
                        help="gamma of the training prior noise S(1 + gamma eps) (default 0.05)")
    parser.add_argument("--no-condition", action="store_true", help="ablation: no condition token (net-notoken)")
    parser.add_argument("--design", choices=("paper", "robust"), default="paper",
                        help="paper: eq. 6, CoG bias from five Seidel numbers (net-paper); robust: offset from a "
                             "robust start, window-frame aberration at any azimuth, level features, per-axis "
                             "sigma by Gaussian NLL (net; docs/network.md). Default paper")
    parser.add_argument("--start-input", action="store_true",
                        help="robust design: the start's offset from the window centre is an input (two more level "
                             "features), so the network can undo the start's scatter at low SNR (docs/network.md); "
                             "--init from a network without it starts with those inputs' weights at 0")
    parser.add_argument("--nll-beta", type=float, default=0.0,
                        help="robust design: beta of the beta-NLL loss, 0 = plain Gaussian NLL (default 0)")
    parser.add_argument("--edge-weight", type=float, default=1.0,
                        help="robust design with --start-input: loss weight of the training spots whose start lies "
                             "more than --edge-px from the window centre (a function of the window, not the label; "
                             "weights scaled to a mean of 1; default 1 = all alike; docs/network.md)")
    parser.add_argument("--edge-px", type=float, default=6.0,
                        help="distance (px, either axis) of the start from the window centre beyond which "
                             "--edge-weight applies (default 6)")
    parser.add_argument("--no-dropout", action="store_true",
                        help="train with every dropout rate at 0 (for fine-tuning to sub-0.1 px labels, where the "
                             "train-mode noise of dropout exceeds the error to remove; docs/finetune.md)")
    parser.add_argument("--precision", choices=("float32", "bfloat16"), default="float32",
                        help="arithmetic of the training forward pass: float32 (default) or bfloat16 (torch.autocast; "
                             "weights, optimizer, loss and validation stay float32) where the device computes it "
                             "natively, refused elsewhere (docs/network.md, Training in bfloat16)")
    parser.add_argument("--seed", type=int, default=0, help="seed of initialisation, dropout, shuffling, noise")
    parser.add_argument("--limit", type=int, default=None, help="use only the first N samples of each split")
    parser.add_argument("--device", default="cpu", help="'cpu' (default) or 'cuda'")
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    parser.add_argument("--max-minutes", type=float, default=None,
                        help="wall-time budget; the run stops at an epoch boundary and can be resumed")
    parser.add_argument("--init", default=None, metavar="CHECKPOINT",
                        help="fine-tune: start from this checkpoint's weights and normalisation (fresh optimizer "
                        "and schedule); its path and sha256 are recorded in the run's config and log")
    parser.add_argument("--resume", action="store_true",
                        help="continue the run in --out from last.pt with its stored configuration "
                        "(only --device, --threads, --max-minutes and --no-progress apply; --data must be the same data "
                        "set, checked by its manifest hash)")
    parser.add_argument("--overwrite", action="store_true",
                        help="--out holds a run: delete its last.pt, best.pt, train_log.jsonl and curves.png and train "
                             "anew (without it, or --resume, such a folder is refused)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from estimator.net.model import NetConfig
    from estimator.net.train import TrainConfig, train

    config = TrainConfig(
        data_dir=args.data,
        out_dir=args.out,
        net=NetConfig(condition=not args.no_condition, design=args.design, start_input=args.start_input,
                      **(dict(conv_dropout=0.0, attention_dropout=0.0, head_dropout=0.0) if args.no_dropout else {})),
        epochs=args.epochs,
        batch_size=args.batch,
        lr=args.lr,
        warmup_epochs=args.warmup_epochs,
        patience=args.patience,
        condition_noise=args.condition_noise,
        seed=args.seed,
        limit=args.limit,
        device=args.device,
        threads=args.threads,
        max_minutes=args.max_minutes,
        progress=not args.no_progress,
        init_checkpoint=args.init,
        nll_beta=args.nll_beta,
        edge_weight=args.edge_weight,
        edge_px=args.edge_px,
        precision=args.precision,
    )
    result = train(config, resume=args.resume, overwrite=args.overwrite)
    print(
        f"{result.stop_reason}: {result.epochs_done} epochs, best validation RMSE {result.best_val_rmse_px:.4g} px "
        f"at epoch {result.best_epoch + 1}, {result.wall_s / 60:.1f} min; checkpoints in {result.out_dir}"
    )
    if result.improved_on_init is False:
        print(f"doublespot train: WARNING: no epoch beat the --init weights on validation "
              f"({result.init_val_rmse_px:.4g} px before training): best.pt is worse than the checkpoint it "
              f"started from; keep that one (or lower --lr)", file=sys.stderr)
    return 0
