"""Picklable renderers and folder fingerprints shared by the campaign tests."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from simulator.campaign.manifest import file_sha256
from simulator.campaign.synthetic import GaussianSpotFrames

SCENE_HASH = "test-scene-0001"
SEED = 2024


@dataclass(frozen=True)
class LoggedFrames:
    """Gaussian-spot frames that log each render to ``log_dir`` and raise at frame ``fail_at``."""

    log_dir: Path
    fail_at: int | None = None
    inner: GaussianSpotFrames = field(default_factory=lambda: GaussianSpotFrames(seed=SEED))

    def __call__(self, index: int):
        if index == self.fail_at:
            raise RuntimeError(f"simulated crash while rendering frame {index}")
        (self.log_dir / f"{index:06d}-{time.monotonic_ns()}").touch()
        return self.inner(index)

    def rendered(self) -> list[int]:
        return sorted(int(p.name.split("-")[0]) for p in self.log_dir.iterdir())


def fingerprint(folder: Path) -> dict[str, str]:
    """``{frame file name: sha256}`` of the frames in ``folder``."""
    return {p.name: file_sha256(p) for p in sorted(folder.glob("frame_*.exr"))}


@dataclass(frozen=True)
class SlowFrames:
    """Small Gaussian-spot frames that take ``delay_s`` each, so a driver can be killed mid-campaign."""

    delay_s: float = 0.4
    inner: GaussianSpotFrames = field(default_factory=lambda: GaussianSpotFrames(seed=SEED, shape=(32, 32)))

    def __call__(self, index: int):
        time.sleep(self.delay_s)
        return self.inner(index)


def proc_table() -> dict[int, tuple[str, int, int]]:
    """``{pid: (state, ppid, session id)}`` of the live processes, from ``/proc`` (zombies left out)."""
    table = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        if fields[0] not in ("Z", "X"):
            table[int(entry.name)] = (fields[0], int(fields[1]), int(fields[3]))
    return table


def descendants(pid: int) -> set[int]:
    """Live processes below ``pid`` (children, grandchildren, ...)."""
    table = proc_table()
    found, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, (_, ppid, _) in table.items() if ppid in frontier} - found
        found |= frontier
    return found


def session_members(sid: int) -> set[int]:
    """Live processes of session ``sid`` (a driver started with ``start_new_session=True`` leads one)."""
    return {p for p, (_, _, session) in proc_table().items() if session == sid}
