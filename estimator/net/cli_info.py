"""``doublespot model-info``: parameters, FLOPs and multiply-adds per forward pass of the network."""
from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--no-condition", action="store_true", help="the ablation without the condition token")
    parser.add_argument("--checkpoint", default=None, help="report the architecture stored in this checkpoint")


def run(args: argparse.Namespace) -> int:
    from estimator.net.checkpoint import load_checkpoint, model_from_checkpoint
    from estimator.net.model import AberrationConditionedNet, NetConfig
    from estimator.net.size import model_size

    if args.checkpoint is not None:
        model = model_from_checkpoint(load_checkpoint(args.checkpoint))
    else:
        model = AberrationConditionedNet(NetConfig(condition=not args.no_condition))
    print(f"aberration-conditioned network (condition token: {'yes' if model.config.condition else 'no'})")
    print(model_size(model).summary())
    return 0
