"""A training data set cut from rendered bench frames, in the synthetic data set's shard format.

Per frame of one or more campaign folders (``doublespot render``), in this order, steps 1 to 3 being the
bench pipeline shared with ``doublespot spacing`` (:func:`simulator.campaign.pipeline.bench_frames`):

1. the file checked against the sha256 its campaign manifest records and read
   (:meth:`simulator.campaign.model.Campaign.read_frame`; a bad frame is an error, or is skipped and
   listed with ``skip_bad_frames``) -> :func:`simulator.detection.frame_to_electrons` (ADU frames of a scene
   with ``[detector.adc]`` become photo-electrons, ``(adu - offset_adu) * gain_e_per_adu``; frames in e-
   stay as they are), so the windows carry the synthetic set's unit and scale (photo-electrons, gain 1);
2. :func:`simulator.detection.detect_spots` with the scene's parameters (in e-); a frame without a
   detected, unmerged front-rear pair is skipped and listed in the manifest;
3. 32 x 32 windows (:func:`simulator.detection.cut_windows`) around the **detected** positions of the
   front and rear spots by default, exactly as the bench's estimators receive them
   (:mod:`estimator.spacing.bench`); ``centres="truth"`` centres them on the paraxial truth instead;
4. labels from the frame's truth header: ``truth_xy = position_px - origin`` (window px, float64),
   ``seidel`` = the truth Seidel vector in the window frame (:func:`simulator.optics.pupil.window_frame_seidel` at
   the spot's azimuth, which the pointing jitter moves by a few mrad from a multiple of pi: snapped within
   ``azimuth_atol_rad``; a spot beyond it skips its frame), optionally times ``1 + relative_error * eps``,
   ``cog_xy`` with the data set's :func:`~simulator.dataset.generate.cog` on the stored float32 window,
   ``bias_xy = cog_xy - truth_xy``;
5. ``signal_e`` (the spot's photo-electrons from the truth), ``energy_in_window`` and the peak fraction of
   the expected spot inside the cut window (the renderer's window, re-rendered with the scene's spot model
   at the truth and checked against the header's energy, shifted onto the cut window), and the peak
   ``snr_db`` (:func:`simulator.detector.snr.snr_db_of`) with the scene's background and its effective
   Gaussian pixel noise ``sqrt(sigma_r^2 + g^2 / 12)`` e- rms (read noise plus the ADC's quantisation).

Frames are split, not spots: a seeded permutation of the used frames (``SeedSequence([seed, SPLIT_SALT])``)
assigns each frame, with both its spots, to one of train / val / test, so no frame leaks across splits.
Sample ``index = 2 g + k`` with ``g`` the frame's position among all recorded frames of all campaigns (in
the order given, frame indices ascending) and ``k`` 0 for front, 1 for rear.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .. import validate
from ..optics.forward import scene_noise
from ..optics.pupil import WINDOW_FRAME_ATOL_RAD
from .config import SPLITS
from .generate import _rms_radius, cog, summarize
from .manifest import FORMAT, begin, finish, prepare_folder
from .shards import write_json_atomic, write_shard

__all__ = ["SPLIT_SALT", "CONDITION_SALT", "CENTRES", "ConversionConfig", "Campaign", "open_campaign",
           "frame_samples", "pair_samples", "split_frames", "convert_campaigns"]

SPLIT_SALT = 0xF4A3E  # keeps the frame permutation's stream apart from the condition-error streams
CONDITION_SALT = 0xC0E1  # condition error of frame i of campaign c: SeedSequence([seed, CONDITION_SALT, c, i])
CENTRES = ("detected", "truth")
MAIN_PATHS = ("front", "rear")


@dataclass(frozen=True)
class ConversionConfig:
    """How frames become samples, and how frames are split.

    Parameters
    ----------
    val_fraction : float
        Share of the used frames in the validation split, in (0, 1); at least one frame.
    test_fraction : float
        Share in the test split, in [0, 1); at least one frame when > 0, none (no test shard) at 0.
        Train takes the rest and must keep at least one frame.
    seed : int
        Seed (>= 0) of the frame split and of the condition error.
    relative_error : float
        Relative standard error per Seidel coefficient of the stored condition ``seidel``, in [0, 1]
        (0: the truth; ``seidel_truth`` always holds the truth).
    centres : {"detected", "truth"}
        Where the windows are cut: around the detected positions (the windows an estimator sees on the
        bench) or around the paraxial truth.
    window : int
        Window side, px (the network's 32).
    azimuth_atol_rad : float
        Largest distance of a spot's aberration azimuth from a multiple of pi that is snapped to the
        window frame, rad (the bench's 0.02; the jitter of the paper's scenes moves it by ~2e-3 rms).
    shard_size : int
        Samples per shard file.
    """

    val_fraction: float = 0.15
    test_fraction: float = 0.15
    seed: int = 0
    relative_error: float = 0.0
    centres: str = "detected"
    window: int = 32
    azimuth_atol_rad: float = WINDOW_FRAME_ATOL_RAD
    shard_size: int = 5_000

    def __post_init__(self) -> None:
        c = "ConversionConfig."
        validate.number(c + "val_fraction", self.val_fraction, 0.0, 1.0, low_open=True, high_open=True)
        validate.number(c + "test_fraction", self.test_fraction, 0.0, 1.0, high_open=True)
        validate.integer(c + "seed", self.seed, 0)
        validate.number(c + "relative_error", self.relative_error, 0.0, 1.0)
        validate.choice(c + "centres", self.centres, CENTRES)
        validate.integer(c + "window", self.window, 4, 512)
        validate.number(c + "azimuth_atol_rad", self.azimuth_atol_rad, 0.0, 0.5, high_open=True)
        validate.integer(c + "shard_size", self.shard_size, 1)
        if self.val_fraction + self.test_fraction >= 1.0:
            raise validate.fail(c + "val_fraction + test_fraction", "< 1 (train keeps the rest)",
                                self.val_fraction + self.test_fraction)

    def split_counts(self, n_frames: int) -> dict[str, int]:
        """Frames per split: ``round(n f)`` for val and test (at least 1 where the fraction is > 0)."""
        val = max(1, int(round(n_frames * self.val_fraction)))
        test = max(1, int(round(n_frames * self.test_fraction))) if self.test_fraction > 0 else 0
        if n_frames - val - test < 1:
            raise ValueError(f"{n_frames} usable frames cannot fill train, val ({val}) and test ({test}); "
                             "render more frames or lower --val-fraction / --test-fraction")
        return {"train": n_frames - val - test, "val": val, "test": test}

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class Campaign:
    """A campaign folder with its scene (hash checked against the campaign manifest).

    Attributes
    ----------
    folder : Path
    scene : simulator.scene.Scene
    manifest : dict
        The campaign's ``manifest.json`` (:class:`simulator.campaign.model.CampaignManifest`, as a dict).
    manifest_sha256 : str
        SHA-256 of that file's bytes.
    frames : tuple of (int, str, str)
        ``(frame_index, file name, sha256)`` of every recorded frame, by index.
    """

    folder: Path
    scene: Any
    manifest: dict = field(repr=False)
    manifest_sha256: str
    frames: tuple[tuple[int, str, str], ...] = field(repr=False)


def open_campaign(folder: str | Path, scene: Any = None, overrides: Sequence[str] = (),
                  scenes_dir: str | Path = "scenes") -> Campaign:
    """Read a campaign folder and the scene its frames were rendered from.

    Parameters
    ----------
    folder : str or Path
        Folder written by ``doublespot render`` (``manifest.json`` + ``frame_XXXXXX.exr``).
    scene : Scene, str, Path or None
        The scene itself, its file, or ``None`` for ``scenes_dir/<scene_name>.toml`` (the name from the
        first frame's truth). A file is loaded with ``sequence.seed`` set to the campaign's seed and then
        ``overrides``, so a campaign rendered with ``--set sequence.seed=S`` needs no further override.
    overrides : sequence of "dotted.key=value"
        Overrides the campaign was rendered with (ignored when ``scene`` is a Scene).

    The folder is read and checked by :meth:`simulator.campaign.model.Campaign.open`.

    Raises
    ------
    ValueError
        Naming the folder when it is not a campaign, has no frames, or its scene hash differs from the
        scene's (the frames were rendered from another scene or other overrides).
    """
    from ..campaign.model import Campaign as CampaignFolder
    from ..scene import Scene, load_scene

    opened = CampaignFolder.open(folder, "CAMPAIGN_DIR:")
    record = opened.manifest
    if not isinstance(scene, Scene):
        if scene is None:
            scene = opened.scene_file(scenes_dir)
        scene = load_scene(scene, [f"sequence.seed={record.seed}", *overrides])
    if scene.scene_hash != record.scene_hash:
        raise ValueError(f"CAMPAIGN_DIR: {str(opened.folder)!r} was rendered from scene hash {record.scene_hash}, "
                         f"but the scene {scene.scene.name!r} given hashes to {scene.scene_hash}; pass --scene and "
                         f"--set overrides that reproduce the campaign's scene")
    return Campaign(opened.folder, scene, record.to_dict(), opened.manifest_sha256, opened.frames)


def _shift_onto(intensity: np.ndarray, source_origin, target_origin, window: int) -> np.ndarray:
    """The part of a window at ``source_origin`` that falls into a ``window``-sized one at ``target_origin``
    (frame px ``(x, y)``), in the target's pixels; zero where the source has none."""
    out = np.zeros((window, window), dtype=np.float64)
    dx, dy = (int(t) - int(s) for t, s in zip(target_origin, source_origin))
    h, w = intensity.shape
    r0, r1 = max(0, -dy), min(window, h - dy)
    c0, c1 = max(0, -dx), min(window, w - dx)
    if r1 > r0 and c1 > c0:
        out[r0:r1, c0:c1] = intensity[r0 + dy:r1 + dy, c0 + dx:c1 + dx]
    return out


def frame_samples(image_e: np.ndarray, truth: dict | Any, scene: Any, params: Any, model: Any,
                  config: ConversionConfig, rng: np.random.Generator | None = None) -> dict[str, np.ndarray] | str:
    """The two samples (front, rear) of one frame, or the reason (a str) it yields none.

    Parameters
    ----------
    image_e : numpy.ndarray, (H, W)
        The frame in photo-electrons, ``[row, col]``.
    truth : dict or FrameTruth
        Its truth header (:mod:`simulator.render.truth`; typed as :class:`simulator.io.frame_truth.FrameTruth`).
    scene : Scene
        The scene it was rendered from.
    params : DetectionParams
        Detection settings for frames in e- (``params_from_scene(scene, "e")``).
    model : SpotModel
        The renderer's spot model of ``scene`` (window ``truth["window_px"]``).
    config : ConversionConfig
    rng : numpy.random.Generator, optional
        Source of the condition error; required when ``config.relative_error > 0``.

    Returns
    -------
    dict or str
        Arrays of the shard format for 2 samples (without ``index`` and ``campaign``), or why not:
        ``"no front-rear pair detected"`` or ``"azimuth ..."``.
    """
    from ..campaign.pipeline import detect_frame

    return pair_samples(detect_frame(image_e, truth, params, config.window), scene, model, config, rng)


def pair_samples(frame: Any, scene: Any, model: Any, config: ConversionConfig,
                 rng: np.random.Generator | None = None) -> dict[str, np.ndarray] | str:
    """The two samples of a frame through the bench pipeline (a :class:`simulator.campaign.pipeline.BenchFrame`
    detected with windows of ``config.window``), or the reason (a str) it yields none; see
    :func:`frame_samples`."""
    from ..detector.snr import snr_db_of
    from ..optics.pupil import window_frame_seidel

    if not frame.has_pair:
        return "no front-rear pair detected"
    spots = frame.truth_spots
    truth_xy = frame.truth_xy
    detected_xy = frame.detected_xy
    cut, origins = frame.cut(config.centres)
    seidel_field = np.array([s.seidel_rad for s in spots], dtype=np.float64)
    azimuth = np.array([s.seidel_azimuth_rad for s in spots], dtype=np.float64)
    try:
        seidel_truth = window_frame_seidel(seidel_field, azimuth, atol=config.azimuth_atol_rad)
    except ValueError as error:
        return f"azimuth beyond azimuth_atol_rad: {error}"
    seidel = seidel_truth
    if config.relative_error > 0:
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy.random.Generator when relative_error > 0; got {rng!r}")
        seidel = seidel_truth * (1.0 + config.relative_error * rng.standard_normal(seidel_truth.shape))

    render_origins = np.array([s.window_origin_px for s in spots], dtype=np.int64)
    rendered = model(seidel_field, truth_xy - render_origins, azimuth)
    recorded = np.array([s.energy_in_window for s in spots])
    if np.max(np.abs(rendered.sum(axis=(1, 2)) - recorded)) > 1e-6:
        raise ValueError(f"frame {frame.truth.frame_index}: the spot model's window energy "
                         f"{rendered.sum(axis=(1, 2)).tolist()} differs from the truth's {recorded.tolist()}: "
                         "the frames were rendered with other spot-model numerics")
    expected = np.stack([_shift_onto(rendered[k], render_origins[k], origins[k], config.window) for k in range(2)])
    peak_fraction = expected.max(axis=(1, 2))
    if np.any(peak_fraction <= 0):
        return "a spot's light lies outside its cut window"
    background_e, read_noise_e = scene_noise(scene)
    power = np.array([s.power for s in spots], dtype=np.float64)
    # float32 holds photo-electron counts (integers, or ADU codes times an integer gain) exactly below 2^24.
    windows = cut.astype(np.float32)
    cog_xy = cog(windows)
    local = truth_xy - origins
    return {
        "windows": windows,
        "truth_xy": local,
        "seidel": seidel,
        "seidel_truth": seidel_truth,
        "azimuth_rad": azimuth,
        "snr_db": snr_db_of(power, peak_fraction, background_e, read_noise_e),
        "signal_e": power,
        "background_e": np.full(2, background_e),
        "read_noise_e": np.full(2, read_noise_e),
        "peak_fraction": peak_fraction,
        "energy_in_window": expected.sum(axis=(1, 2)),
        "spot_rms_radius_px": _rms_radius(expected),
        "cog_xy": cog_xy,
        "bias_xy": cog_xy - local,
        "origin_xy": origins.astype(np.int64),
        "detected_xy": detected_xy,
        "frame_index": np.full(2, int(frame.truth.frame_index), dtype=np.int64),
        "path": np.array(MAIN_PATHS),
        "scene_hash": np.array([frame.truth.scene_hash] * 2),
    }


def split_frames(n_frames: int, config: ConversionConfig) -> np.ndarray:
    """Split of each used frame (0 train, 1 val, 2 test, in :data:`SPLITS` order), from a permutation
    seeded by ``(seed, SPLIT_SALT)``."""
    counts = config.split_counts(n_frames)
    perm = np.random.default_rng([config.seed, SPLIT_SALT]).permutation(n_frames)
    labels = np.empty(n_frames, dtype=np.int64)
    lo = 0
    for k, split in enumerate(SPLITS):
        labels[perm[lo:lo + counts[split]]] = k
        lo += counts[split]
    return labels


def _spot_model(scene: Any, window: int) -> Any:
    from ..optics import Numerics, SpotModel

    p, w0_over_r = scene.psf_sampling()
    return SpotModel(p, w0_over_r, window=window, stop=scene.stop is not None, numerics=Numerics())


def convert_campaigns(campaigns: Sequence[Campaign], out_dir: str | Path, config: ConversionConfig | None = None,
                      progress: bool = True, overwrite: bool = False, skip_bad_frames: bool = False) -> dict:
    """Convert the frames of ``campaigns`` into a data set folder; return its manifest.

    Writes ``{split}-{k:03d}.npz`` shards (samples sorted by ``index``), ``manifest.json`` (the layout of
    ``doublespot dataset``'s plus ``source``, ``conversion``, ``campaigns`` with their scene hashes and
    manifest sha256, ``split_frames`` and the ``skipped`` frames; no timings, so the same inputs give the
    same bytes) and ``summary.json`` (:func:`~simulator.dataset.generate.summarize` plus timings).
    Each frame file is checked against its campaign manifest's sha256 as it is read
    (:func:`simulator.campaign.pipeline.bench_frames`); with ``skip_bad_frames`` a missing, changed
    or unreadable frame is left out and listed in ``skipped`` (reason ``"bad frame: ..."``) instead of
    raising. The output folder is checked, marked unfinished and cleaned of stale shards as by
    ``doublespot dataset`` (:mod:`simulator.dataset.manifest`; ``overwrite`` deletes another data set there).

    Raises
    ------
    ValueError
        For an empty ``campaigns``, two campaigns holding the same frame (same scene hash, seed and frame
        index: they would leak across splits), a frame whose sha256 differs from its manifest
        (:class:`~simulator.campaign.verified.BadFrameError`), an output folder holding another data set
        (:class:`~simulator.errors.RefusedError`), or too few usable frames for the splits.
    """
    from tqdm import tqdm

    from .. import __version__
    from ..campaign.pipeline import bench_frames

    config = config or ConversionConfig()
    campaigns = list(campaigns)
    if not campaigns:
        raise ValueError("campaigns: give at least one campaign folder")
    seen: dict[tuple[str, int, int], str] = {}
    for c in campaigns:
        for index, name, _ in c.frames:
            key = (c.manifest["scene_hash"], int(c.manifest["seed"]), index)
            if key in seen:
                raise ValueError(f"CAMPAIGN_DIR: frame {index} of {str(c.folder)!r} is the same frame as in "
                                 f"{seen[key]!r} (same scene hash and seed); it would leak across splits")
            seen[key] = str(c.folder)
    out = Path(out_dir)
    identity = {"format": FORMAT, "source": "rendered campaigns", "software_version": __version__,
                "seed": config.seed, "conversion": config.to_dict(),
                "campaigns": [{"scene_hash": c.manifest["scene_hash"], "seed": int(c.manifest["seed"]),
                               "manifest_sha256": c.manifest_sha256} for c in campaigns]}
    prepare_folder(out, identity, overwrite)  # refuses another data set before any frame is read
    t0 = time.perf_counter()
    samples: list[dict[str, np.ndarray]] = []
    skipped: list[dict[str, Any]] = []
    used = [0] * len(campaigns)
    g = 0
    bar = tqdm(total=sum(len(c.frames) for c in campaigns), desc="frames", unit="frame", disable=not progress)
    for ci, c in enumerate(campaigns):
        model = _spot_model(c.scene, c.scene.psf.window_px)
        for frame in bench_frames(_folder_of(c), c.scene, config.window, skip_bad_frames=skip_bad_frames):
            index = frame.frame.index
            if frame.error is not None:
                skipped.append({"campaign": ci, "frame_index": index, "reason": f"bad frame: {frame.error}"})
                g += 1
                bar.update(1)
                continue
            rng = np.random.default_rng([config.seed, CONDITION_SALT, ci, index]) if config.relative_error else None
            result = pair_samples(frame, c.scene, model, config, rng)
            if isinstance(result, str):
                skipped.append({"campaign": ci, "frame_index": index, "reason": result})
            else:
                result["index"] = 2 * g + np.arange(2, dtype=np.int64)
                result["campaign"] = np.full(2, ci, dtype=np.int64)
                samples.append(result)
                used[ci] += 1
            g += 1
            bar.update(1)
    bar.close()
    labels = split_frames(len(samples), config)
    begin(out, identity, overwrite)  # every frame read and split: from here until finish() loaders refuse the folder
    files, split_sizes = [], {}
    for k, split in enumerate(SPLITS):
        chosen = [s for s, label in zip(samples, labels) if label == k]
        split_sizes[split] = 2 * len(chosen)
        if not chosen:
            continue
        arrays = {key: np.concatenate([s[key] for s in chosen]) for key in chosen[0]}
        for j, lo in enumerate(range(0, split_sizes[split], config.shard_size)):
            part = {key: v[lo:lo + config.shard_size] for key, v in arrays.items()}
            shard = f"{split}-{j:03d}.npz"
            files.append({"name": shard, "split": split, "n": int(part["index"].size),
                          "sha256": write_shard(out / shard, part)})
    manifest = {
        "format": "doublespot-dataset/1",
        "source": "rendered campaigns",
        "software_version": __version__,
        "n": sum(split_sizes.values()),
        "seed": config.seed,
        "split_sizes": split_sizes,
        "split_frames": config.split_counts(len(samples)),
        "split_rule": "by frame: seeded permutation of the used frames (seed, salt 0xF4A3E); both spots of a "
                      "frame in one split; index = 2 g + (0 front, 1 rear), g = frame's position over all "
                      "recorded frames of the campaigns in order",
        "conversion": config.to_dict(),
        "windows": f"{config.window} x {config.window} around the {config.centres} front and rear positions; "
                   "frames converted to photo-electrons with the scene's [detector.adc]",
        "campaigns": [_campaign_record(c, used[ci]) for ci, c in enumerate(campaigns)],
        "skipped": skipped,
        "snr_definition": "peak SNR: 20 log10(S_peak / sqrt(S_peak + B + sigma^2)), S_peak the expected spot's "
                          "brightest pixel in the cut window, sigma the effective read noise, see docs/noise.md",
        "units": {"windows": "photo-electrons (gain 1), float32", "truth_xy": "window px, x = column, y = row",
                  "seidel": "rad, window frame (azimuth snapped to 0 or pi), times (1 + relative_error eps)",
                  "seidel_truth": "rad, window frame", "azimuth_rad": "rad, the truth's aberration azimuth",
                  "signal_e": "total e- of the spot over the whole plane", "background_e": "e- per pixel",
                  "read_noise_e": "e- rms, sqrt(sigma_r^2 + gain^2 / 12) with an ADC",
                  "origin_xy": "frame px of window pixel [0, 0]", "detected_xy": "frame px",
                  "frame_index": "the frame's index in its campaign", "campaign": "position in 'campaigns'",
                  "path": "front or rear", "scene_hash": "scene of the frame"},
        "files": files,
    }
    seconds = time.perf_counter() - t0
    summary = summarize({k: np.concatenate([s[k] for s in samples]) for k in
                         ("snr_db", "signal_e", "energy_in_window", "spot_rms_radius_px", "bias_xy",
                          "peak_fraction")}) if samples else {}
    summary.update({"n": manifest["n"], "frames_used": len(samples), "frames_skipped": len(skipped),
                    "conversion_seconds": seconds, "frames_per_second": g / seconds if seconds > 0 else None})
    write_json_atomic(out / "summary.json", summary)
    return finish(out, manifest)  # "complete": true, written last


def _folder_of(c: Campaign) -> Any:
    """The checked campaign folder of ``c`` (:class:`simulator.campaign.model.Campaign`), for the pipeline."""
    from ..campaign.model import Campaign as CampaignFolder
    from ..campaign.model import CampaignManifest, RecordedFrame

    manifest = CampaignManifest.from_dict(c.manifest, c.folder / "manifest.json")
    return CampaignFolder(Path(c.folder), manifest, c.manifest_sha256, tuple(RecordedFrame(*f) for f in c.frames))


def _campaign_record(c: Campaign, n_used: int) -> dict[str, Any]:
    background_e, read_noise_e = scene_noise(c.scene)
    p, w0_over_r = c.scene.psf_sampling()
    return {
        "folder": str(c.folder),
        "scene_name": c.scene.scene.name,
        "scene_hash": c.scene.scene_hash,
        "seed": int(c.manifest["seed"]),
        "manifest_sha256": c.manifest_sha256,
        "status": c.manifest.get("status"),
        "n_frames": len(c.frames),
        "n_used": n_used,
        "optics": {"pixels_per_lambda_f_over_d": float(p), "w0_over_r": float(w0_over_r),
                   "render_window_px": int(c.scene.psf.window_px), "stop": c.scene.stop is not None,
                   "background_e": background_e, "read_noise_e": read_noise_e},
    }
