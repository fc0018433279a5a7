"""The run folder of ``doublespot train``: a finished run is never trained into by accident.

:func:`train` (``estimator.net.train``) calls :func:`check_run_folder` before it loads anything:

- a folder that holds a run (any of ``last.pt``, ``best.pt``, ``train_log.jsonl``, ``curves.png``) is
  refused unless ``resume`` (continue it from ``last.pt``) or ``overwrite`` (delete those files and train
  anew; :func:`clear_run` does it once the data set and any ``--init`` checkpoint have been checked, so a
  run that fails its checks leaves the old files in place);
- ``resume`` needs ``last.pt`` and the same data set: :func:`check_same_data` compares the SHA-256 of
  the given data set's ``manifest.json`` with the one the checkpoint recorded;
- ``resume`` and ``overwrite`` together are an error.
"""
from __future__ import annotations

import contextlib
from collections.abc import Sequence
from pathlib import Path

from simulator.errors import InputError, RefusedError, UsageError

__all__ = ["check_run_folder", "check_same_data", "clear_run"]


def check_run_folder(out_dir: str | Path, run_files: Sequence[str], last: str, resume: bool = False,
                     overwrite: bool = False) -> list[str]:
    """Check ``out_dir`` for a run (module notes); return the run files it holds.

    Raises
    ------
    UsageError
        For ``resume`` with ``overwrite``, or an ``out_dir`` that is a file.
    InputError
        For ``resume`` without ``out_dir/last``.
    RefusedError
        When ``out_dir`` holds a run and neither ``resume`` nor ``overwrite`` is given (nothing is changed).
    """
    out = Path(out_dir)
    if resume and overwrite:
        raise UsageError("--resume and --overwrite: give one (--resume continues the run in --out, --overwrite "
                         "deletes it and trains anew)")
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {str(out)!r} is a file, not a run folder")
    held = [name for name in run_files if (out / name).exists()]
    if resume:
        if not (out / last).is_file():
            raise InputError(f"--resume: {str(out / last)!r} does not exist, so there is no run to resume in --out "
                             f"{str(out)!r} (drop --resume to start one)")
        return held
    if held and not overwrite:
        raise RefusedError(f"--out {str(out)!r} holds a training run ({', '.join(held)}); nothing was changed: pass "
                           "--resume to continue it, --overwrite to delete it and train anew, or use another folder")
    return held


def check_same_data(data_hash: str, stored_hash: str, data_dir: str | Path, out_dir: str | Path) -> None:
    """Raise :class:`UsageError` naming ``--data`` when a resumed run is given another data set."""
    if data_hash != stored_hash:
        raise UsageError(f"--data {str(data_dir)!r}: its manifest.json (sha256 {data_hash[:12]}...) is not the data set "
                         f"the run in {str(out_dir)!r} was trained on ({stored_hash[:12]}...); --resume continues "
                         "on the same data set: pass that one, or start a new run (another --out, or --overwrite)")


def clear_run(out_dir: str | Path, run_files: Sequence[str], keep: str | Path | None = None) -> list[str]:
    """Delete the run files (and leftovers of interrupted checkpoint writes) in ``out_dir``; return their names.

    ``keep`` is a file that must survive (the ``--init`` checkpoint): deleting it raises :class:`UsageError`.
    """
    out = Path(out_dir)
    names = [name for name in run_files if (out / name).exists()]
    if keep is not None and Path(keep).exists():
        for name in names:
            if (out / name).resolve() == Path(keep).resolve():
                raise UsageError(f"--init {str(keep)!r} is a file of the run that --overwrite would delete; copy it "
                                 "elsewhere first")
    for name in names:
        with contextlib.suppress(FileNotFoundError):
            (out / name).unlink()
    for leftover in out.glob("*.pt.tmp") if out.is_dir() else ():
        with contextlib.suppress(FileNotFoundError):
            leftover.unlink()
    return names
