"""The ``doublespot`` command line: one entry point, one subcommand per workflow.

Each subcommand lives in its own module, which provides ``add_arguments(parser)`` and ``run(args) -> int``;
the table below maps names to modules, imported only when the subcommand runs.

Errors: :func:`main` reports every expected failure (:data:`simulator.errors.EXPECTED`: a bad command
line, this package's errors, the ``ValueError`` of argument and input checks, ``OSError``) as one line
``doublespot COMMAND: error: MESSAGE`` on stderr and returns 2; ``--debug`` (before or after the command)
adds the traceback. Commands therefore raise instead of printing their own errors (``docs/reliability.md``).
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


class CommandLineError(Exception):
    """A command line argparse rejects: ``prog`` is the (sub)command's name, ``message`` argparse's text."""

    def __init__(self, prog: str, message: str) -> None:
        super().__init__(message)
        self.prog = prog


class _Parser(argparse.ArgumentParser):
    """An argument parser that raises :class:`CommandLineError` instead of printing usage and exiting."""

    def error(self, message: str):  # noqa: D102 - argparse's hook
        raise CommandLineError(self.prog, f"{message} (see {self.prog} --help)")


_DEBUG_HELP = "on an error, print the traceback as well as the one-line message"


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="doublespot",
        description="Wedge double-spot bench simulator and sub-pixel spot estimators.",
    )
    parser.add_argument("--debug", action="store_true", help=_DEBUG_HELP)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=_DEBUG_HELP)
        importlib.import_module(module).add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``doublespot`` with ``argv`` (default: ``sys.argv[1:]``) and return the exit status.

    0 on success; 2 with one line ``doublespot COMMAND: error: ...`` on stderr for a bad command line or
    an expected failure (:data:`simulator.errors.EXPECTED`); any other exception propagates (a bug).
    """
    from simulator.errors import EXPECTED, report

    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        args, extra = build_parser().parse_known_args(argv)
        if extra:  # name the command whose options these are not
            prog = f"doublespot {args.command}"
            raise CommandLineError(prog, f"unrecognized arguments: {' '.join(extra)} (see {prog} --help)")
    except CommandLineError as error:
        command = error.prog.removeprefix("doublespot").strip()
        return report(command, error, debug="--debug" in argv)
    try:
        return int(importlib.import_module(args._module).run(args) or 0)
    except EXPECTED as error:
        return report(args.command, error, debug=args.debug)


if __name__ == "__main__":
    sys.exit(main())
