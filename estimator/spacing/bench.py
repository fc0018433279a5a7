"""Spacing invariance end to end on the rendered wedge bench (paper Section 4).

Per frame a campaign folder's manifest records (``doublespot render``), through the bench pipeline shared
with ``doublespot dataset-from-campaign`` (:mod:`simulator.campaign.pipeline`): the file checked against its
recorded sha256 as it is read (a bad frame is an error, or is left out and counted with
``skip_bad_frames``) -> :func:`simulator.detection.frame_to_electrons` ->
:func:`simulator.detection.detect_spots` (the scene's parameters, in e-) -> the front and rear windows ->
priors -> every estimator -> the spacing, compared with the truth of the frame's EXR header (the paraxial
points of its ``front`` and ``rear`` spots).

Priors:

- ``"perturbed 1%"`` (default): :func:`simulator.detection.calibration_priors` at the *detected*
  positions with ``relative_error`` (1 %, an interferometric calibration's accuracy), drawn from an
  explicit generator, and the field azimuth there;
- ``"exact"``: the Seidel vector and azimuth of each spot from the truth header, labelled so.

Frames without a detected front-rear pair (a merged or missing spot) are counted in ``n_missed`` and left
out. The bound of each frame is the CRLB of both spots at their truth (Seidel vector, azimuth, power in
e-) with the scene's background and an effective Gaussian noise ``sqrt(sigma_r^2 + g^2 / 12)`` e- rms
(read noise plus the quantisation of an ADC of gain ``g`` e- per ADU), the same noise the MLE assumes.
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np

from estimator.spacing.roster import Optics, Roster, build_roster
from estimator.spacing.sequence import SequenceResult, evaluate_sequence
from simulator.optics.forward import scene_noise

__all__ = ["BenchFrames", "bench_optics", "collect_frames", "find_scene", "priors_label", "render_sequence",
           "run_bench"]


def priors_label(relative_error: float, exact: bool) -> str:
    """``"exact"`` or ``"perturbed <error>%"``, the label every report carries."""
    return "exact" if exact else f"perturbed {100 * relative_error:g}%"


def bench_optics(scene: Any) -> Optics:
    """Spot-model sampling of ``scene`` and its effective per-pixel Gaussian noise in e- (module notes)."""
    p, w0_over_r = scene.psf_sampling()
    _, read_noise_e = scene_noise(scene)
    return Optics(pixels_per_lambda_f_over_d=float(p), w0_over_r=float(w0_over_r), window=int(scene.psf.window_px),
                  stop=scene.stop is not None, read_noise_e=read_noise_e)


def render_sequence(scene_path: str | Path, n_frames: int, out_dir: str | Path, overrides: Any = None,
                    workers: int = 1, progress: bool = True) -> Path:
    """Render (or resume) frames ``0 .. n_frames - 1`` of a scene into ``out_dir``; returns the folder."""
    from simulator.campaign import run_campaign
    from simulator.render import FrameRenderer
    from simulator.scene import load_scene

    scene = load_scene(scene_path, overrides)
    renderer = FrameRenderer(scene)
    run_campaign(renderer, n_frames, out_dir, workers=workers, scene_hash=scene.scene_hash, seed=renderer.seed,
                 progress=progress, compression=renderer.compression)
    return Path(out_dir)


def find_scene(folder: str | Path, scene_path: str | Path | None = None, overrides: Any = None,
               scenes_dir: str | Path = "scenes") -> Any:
    """The scene of a campaign folder: ``scene_path`` or ``scenes_dir/<scene_name>.toml`` of its frames.

    Raises
    ------
    ValueError
        Naming the folder when it holds no manifest, or when the scene's hash differs from the
        campaign's (the frames were rendered from another version of the scene: pass ``--scene`` and
        ``--set`` overrides that reproduce it); naming ``--scene`` when ``scenes_dir/<scene_name>.toml``
        does not exist (a relative ``scenes_dir`` is taken from the current folder).
    """
    from simulator.campaign.model import Campaign
    from simulator.scene import load_scene

    folder = Path(folder)
    campaign = Campaign.open(folder, "SCENE_OR_DIR")
    if scene_path is None:
        scene_path = campaign.scene_file(scenes_dir, "SCENE_OR_DIR")
    scene = load_scene(scene_path, overrides)
    if scene.scene_hash != campaign.identity.scene_hash:
        raise ValueError(
            f"SCENE_OR_DIR: the campaign {str(folder)!r} was rendered from scene hash {campaign.identity.scene_hash}, "
            f"but {str(scene_path)!r} (with the overrides given) hashes to {scene.scene_hash}; pass --scene and "
            f"--set overrides that reproduce the campaign's scene"
        )
    return scene


@dataclasses.dataclass(frozen=True)
class BenchFrames:
    """Windows, priors and truth of the frames of a campaign with a detected pair (``2F`` windows)."""

    windows: np.ndarray
    origins: np.ndarray
    priors: np.ndarray
    azimuth_rad: np.ndarray
    truth: np.ndarray
    truth_seidel: np.ndarray
    truth_azimuth_rad: np.ndarray
    power_e: np.ndarray
    frame_index: np.ndarray
    n_missed: int
    scene_name: str
    bad_frames: tuple[str, ...] = ()
    """Recorded frames left out because they were missing or differed from their sha256 (only with
    ``skip_bad_frames``)."""


def collect_frames(folder: str | Path, scene: Any, rng: np.random.Generator, relative_error: float = 0.01,
                   exact_priors: bool = False, max_frames: int | None = None,
                   skip_bad_frames: bool = False) -> BenchFrames:
    """Detect, cut and attach priors for the frames ``manifest.json`` of ``folder`` records (by index; the
    first ``max_frames`` only when given), each checked against its recorded sha256 as it is read: the
    bench pipeline :func:`simulator.campaign.pipeline.bench_frames`, windows around the detected
    positions. A missing or changed frame raises naming it; with ``skip_bad_frames`` it is left out and
    listed in ``bad_frames``."""
    from simulator.campaign.model import Campaign
    from simulator.campaign.pipeline import bench_frames
    from simulator.detection import calibration_priors

    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng: {rng!r} must be a numpy.random.Generator")
    if not (math.isfinite(relative_error) and 0 <= relative_error <= 1):
        raise ValueError(f"relative_error: {relative_error!r} must be in [0, 1]")
    campaign = Campaign.open(folder, "SCENE_OR_DIR")
    files = campaign.frames
    if max_frames is not None:
        files = files[:max_frames]
    bad: list[str] = []
    keys = ("windows", "origins", "priors", "azimuth", "truth", "truth_seidel", "truth_azimuth", "power", "index")
    acc: dict[str, list] = {k: [] for k in keys}
    missed = 0
    name = scene.scene.name
    for frame in bench_frames(campaign, scene, frames=files, skip_bad_frames=skip_bad_frames, argument="SCENE_OR_DIR",
                              note="--skip-bad-frames leaves such frames out and counts them"):
        if frame.error is not None:
            bad.append(frame.frame.file)
            continue
        if not frame.has_pair:
            missed += 1
            continue
        windows, origins = frame.cut("detected")
        true_spots = frame.truth_spots
        t_seidel = np.array([s.seidel_rad for s in true_spots], dtype=np.float64)
        t_azimuth = np.array([s.seidel_azimuth_rad for s in true_spots], dtype=np.float64)
        if exact_priors:
            seidel, azimuth = t_seidel, t_azimuth
        else:
            cal = calibration_priors(scene, [[s.x_px, s.y_px] for s in frame.detected_spots], rng, relative_error,
                                     paths=["front", "rear"])
            seidel, azimuth = cal.seidel, cal.azimuth_rad
        for key, value in (("windows", windows), ("origins", origins), ("priors", seidel), ("azimuth", azimuth),
                           ("truth_seidel", t_seidel), ("truth_azimuth", t_azimuth)):
            acc[key].append(np.asarray(value, dtype=np.float64))
        acc["truth"].append(frame.truth_xy)
        acc["power"].append(np.array([s.power for s in true_spots], dtype=np.float64))
        acc["index"].append(frame.truth.frame_index)
    if not acc["truth"]:
        raise ValueError(f"SCENE_OR_DIR: no frame of {str(folder)!r} has a detected front-rear pair")
    cat = {k: np.concatenate(acc[k]) for k in keys if k not in ("truth", "index")}
    return BenchFrames(cat["windows"], cat["origins"], cat["priors"], cat["azimuth"], np.stack(acc["truth"]),
                       cat["truth_seidel"], cat["truth_azimuth"], cat["power"], np.array(acc["index"]), missed, name,
                       tuple(bad))


def _bound_covariance(frames: BenchFrames, scene: Any, optics: Optics) -> np.ndarray:
    from estimator.bound import crlb
    from simulator.optics import SpotModel

    model = SpotModel(optics.pixels_per_lambda_f_over_d, optics.w0_over_r, window=optics.window, stop=optics.stop)
    local = frames.truth.reshape(-1, 2) - frames.origins
    background = scene.background.level_e if scene.background is not None else 0.0
    bound = crlb(frames.truth_seidel, local, frames.power_e, background, optics.read_noise_e, model=model,
                 azimuth_rad=frames.truth_azimuth_rad)
    return bound.covariance[:, :2, :2]


def run_bench(folder: str | Path, scene: Any, rng: np.random.Generator, relative_error: float = 0.01,
              exact_priors: bool = False, max_frames: int | None = None,
              roster: Roster | None = None, skip_bad_frames: bool = False) -> tuple[SequenceResult, BenchFrames]:
    """Every estimator on the frames of a campaign folder (module notes; ``skip_bad_frames`` as for
    :func:`collect_frames`)."""
    frames = collect_frames(folder, scene, rng, relative_error, exact_priors, max_frames, skip_bad_frames)
    optics = bench_optics(scene)
    roster = roster or build_roster(optics)
    result = evaluate_sequence(frames.scene_name, roster, frames.windows, frames.priors, frames.azimuth_rad,
                               frames.origins, frames.truth, priors_label(relative_error, exact_priors),
                               bound_cov=_bound_covariance(frames, scene, optics))
    return result, frames
