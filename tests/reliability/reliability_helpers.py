"""Helpers of the reliability suite: the one-line error check and folder snapshots.

Every command is run in-process through :func:`simulator.cli.main`; :func:`fails` asserts the error
convention (exit 2, exactly one line ``doublespot COMMAND: error: ...`` on stderr naming what is wrong)
and :func:`snapshot` lets a test assert that a refused command changed no file.
"""
from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

from simulator.cli import COMMANDS, main

ROOT = Path(__file__).resolve().parents[2]
SCENE_49 = ROOT / "scenes" / "wedge-49px.toml"
TRAIN_ARGS = ["--epochs", "1", "--batch", "8", "--limit", "8", "--threads", "1", "--no-progress"]


def fails(capsys, argv: list[str], *needles: str) -> str:
    """Run ``doublespot argv``; assert exit 2 and one stderr line ``doublespot CMD: error: ...`` holding every
    needle; return that line."""
    capsys.readouterr()
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    command = next((str(a) for a in argv if str(a) in COMMANDS), "")
    assert code == 2, f"exit {code}, stderr: {err}"
    assert len(lines) == 1, f"expected one line, got: {err!r}"
    assert lines[0].startswith(f"doublespot {command}: error: " if command else "doublespot: error: "), lines[0]
    for needle in needles:
        assert needle in lines[0], f"{needle!r} not in {lines[0]!r}"
    return lines[0]


def succeeds(capsys, argv: list[str]) -> str:
    """Run ``doublespot argv``; assert exit 0; return stdout."""
    capsys.readouterr()
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert code == 0, f"exit {code}, stderr: {err}"
    return out


def snapshot(folder: Path) -> dict[str, str]:
    """``{relative path: sha256}`` of every file below ``folder`` (the campaign lock file aside)."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and p.name != ".campaign.lock"}


def copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst
