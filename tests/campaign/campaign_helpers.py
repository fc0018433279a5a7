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
