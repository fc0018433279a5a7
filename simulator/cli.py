"""The ``doublespot`` command line: one entry point, one subcommand per workflow.

Each subcommand lives in its own module, which provides ``add_arguments(parser)`` and ``run(args) -> int``;
the table below maps names to modules, imported only when the subcommand runs.
"""
from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS: dict[str, tuple[str, str]] = {
    # name: (module, one-line help)
    "dataset": ("simulator.dataset.cli", "Generate the synthetic spot data set (paper Section 2.2)"),
    "dataset-from-campaign": ("simulator.dataset.cli_campaign", "A training data set cut from rendered campaign frames"),
    "model-info": ("estimator.net.cli_info", "Parameters, FLOPs and multiply-adds of the network"),
    "train": ("estimator.net.cli", "Train the aberration-conditioned network on a data set"),
    "export-onnx": ("estimator.net.cli_export", "Export a trained network to ONNX and check it against PyTorch"),
    "trace": ("simulator.geometry.cli", "Trace a wedge scene's spots (positions, powers, Seidel vectors)"),
    "render": ("simulator.render.cli", "Render a scene's frames to OpenEXR as a resumable campaign"),
    "preview": ("simulator.render.cli_preview", "Write a PNG preview of a frame with its spots marked"),
    "evaluate": ("estimator.evaluate.cli", "Accuracy versus time of every estimator against the Cramer-Rao bound"),
    "spacing": ("estimator.spacing.cli", "Spacing invariance: simulated double-spot test and rendered bench"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="doublespot",
        description="Wedge double-spot bench simulator and sub-pixel spot estimators.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        importlib.import_module(module).add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``doublespot`` with ``argv`` (default: ``sys.argv[1:]``) and return the exit status."""
    args = build_parser().parse_args(argv)
    return int(importlib.import_module(args._module).run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
