"""Generation of the synthetic spot data set (paper Section 2.2).

Every sample ``i`` (a global index in ``[0, n)``) draws its Seidel vector, truth position, SNR and noise
from its own generator ``SeedSequence([seed, i])``, so a sample is the same whichever shard, split or
order produces it.  A seeded permutation assigns each index to exactly one split (no leakage).
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..detector.noise import expected_electrons, read_noise, shot_noise
from ..detector.snr import peak_fraction_of, photons_for_snr
from ..optics import SpotModel
from .config import SPLITS, DatasetConfig, detector_of, effective_read_noise
from .manifest import FORMAT, begin, finish, prepare_folder
from .shards import write_json_atomic, write_shard

__all__ = ["split_indices", "draw_parameters", "make_samples", "generate", "cog", "summarize"]

SPLIT_SALT = 0x5B117  # keeps the split permutation's stream apart from the per-sample streams


def split_indices(config: DatasetConfig) -> dict[str, np.ndarray]:
    """Sorted global indices of each split, from a permutation seeded by (seed, SPLIT_SALT)."""
    perm = np.random.default_rng([config.seed, SPLIT_SALT]).permutation(config.n)
    sizes = config.split_sizes()
    out, lo = {}, 0
    for split in SPLITS:
        out[split] = np.sort(perm[lo:lo + sizes[split]])
        lo += sizes[split]
    return out


def _sample_rng(seed: int, index: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, int(index)]))


def draw_parameters(config: DatasetConfig, indices: np.ndarray) -> tuple[list, dict[str, np.ndarray]]:
    """Per-sample generators (positioned after the parameter draws) and the drawn parameters."""
    rngs, seidel, offset, snr, background, read, azimuth = [], [], [], [], [], [], []
    lo, hi = config.snr_db_range
    for i in indices:
        rng = _sample_rng(config.seed, i)
        seidel.append(rng.uniform(-config.seidel_range_rad, config.seidel_range_rad, 5))
        offset.append(rng.uniform(-config.translation_px, config.translation_px, 2))
        snr.append(rng.uniform(lo, hi))
        # Optional draws come after the paper's three, so the paper's set keeps its streams.
        if config.background_e_range is not None:
            background.append(rng.uniform(*config.background_e_range))
        if config.read_noise_e_range is not None:
            read.append(rng.uniform(*config.read_noise_e_range))
        if config.random_azimuth:
            azimuth.append(rng.uniform(0.0, 2.0 * np.pi))
        rngs.append(rng)
    centre = (config.window - 1) / 2.0
    n = len(rngs)
    params = {
        "seidel": np.array(seidel, dtype=np.float64).reshape(-1, 5),
        "truth_xy": centre + np.array(offset, dtype=np.float64).reshape(-1, 2),
        "snr_db": np.array(snr, dtype=np.float64),
        "background_e": np.array(background, dtype=np.float64) if background
        else np.full(n, float(config.background_e)),
        "raw_read_noise_e": np.array(read, dtype=np.float64) if read else np.full(n, float(config.read_noise_e)),
    }
    if config.random_azimuth:
        params["azimuth_rad"] = np.array(azimuth, dtype=np.float64)
    elif config.azimuth_rad is not None:
        params["azimuth_rad"] = np.full(n, config.azimuth_rad, dtype=np.float64)
    return rngs, params


def cog(windows: np.ndarray) -> np.ndarray:
    """Plain centre of gravity (paper eq. 3) over each window, (B, 2) float64 ``(x, y)`` window px.

    Sums run in float64 over float64 copies of the pixels. A window whose sum is not positive returns its
    geometric centre.
    """
    w = np.asarray(windows, dtype=np.float64)
    h, wd = w.shape[-2:]
    total = w.sum(axis=(1, 2))
    ok = total > 0
    safe = np.where(ok, total, 1.0)
    x = (w.sum(axis=1) * np.arange(wd)).sum(axis=1) / safe
    y = (w.sum(axis=2) * np.arange(h)).sum(axis=1) / safe
    return np.where(ok[:, None], np.stack([x, y], axis=1), np.array([(wd - 1) / 2, (h - 1) / 2]))


def make_samples(config: DatasetConfig, indices: np.ndarray, model: SpotModel | None = None) -> dict[str, np.ndarray]:
    """Render, add noise and label the samples with the given global indices (any order, any subset)."""
    indices = np.asarray(indices, dtype=np.int64)
    model = model or spot_model(config)
    rngs, params = draw_parameters(config, indices)
    intensity = model(params["seidel"], params["truth_xy"], azimuth_rad=params.get("azimuth_rad"))
    peak = peak_fraction_of(intensity)
    background = params["background_e"]
    read_e = effective_read_noise(params["raw_read_noise_e"], config.adc)
    signal = photons_for_snr(params["snr_db"], peak, background, read_e)
    expected = expected_electrons(intensity, signal, background)
    windows = np.empty(expected.shape, dtype=np.float32)
    for k, rng in enumerate(rngs):
        if config.adc is None:
            counts = shot_noise(expected[k], rng)
            # float32 holds the counts (integers < 2^24) exactly and the read-noise part to ~1e-7 relative.
            windows[k] = read_noise(counts, params["raw_read_noise_e"][k], rng).astype(np.float32)
        else:
            gain, _, offset = config.adc
            codes = detector_of(float(params["raw_read_noise_e"][k]), config.adc)(expected[k], rng)
            # Codes are integers < 2^24 and (code - offset) * gain is exact in float64; float32 keeps
            # it to ~1e-7 relative.
            windows[k] = ((codes - offset) * gain).astype(np.float32)
    cog_xy = cog(windows)
    extra = {} if "azimuth_rad" not in params else {"azimuth_rad": params["azimuth_rad"]}
    return {
        "index": indices,
        "windows": windows,
        "truth_xy": params["truth_xy"],
        "seidel": params["seidel"],
        "snr_db": params["snr_db"],
        "signal_e": signal,
        "background_e": np.asarray(background, dtype=np.float64),
        "read_noise_e": np.asarray(read_e, dtype=np.float64),
        **extra,
        "peak_fraction": peak,
        "energy_in_window": intensity.sum(axis=(1, 2)),
        "spot_rms_radius_px": _rms_radius(intensity),
        "cog_xy": cog_xy,
        "bias_xy": cog_xy - params["truth_xy"],
    }


def _rms_radius(intensity: np.ndarray) -> np.ndarray:
    """Second-moment radius sqrt(<r^2>) of the noiseless window about its own centroid, px."""
    c = cog(intensity)
    h, w = intensity.shape[-2:]
    yy, xx = np.mgrid[0:h, 0:w]
    r2 = (xx[None] - c[:, 0, None, None]) ** 2 + (yy[None] - c[:, 1, None, None]) ** 2
    return np.sqrt((intensity * r2).sum(axis=(1, 2)) / intensity.sum(axis=(1, 2)))


def spot_model(config: DatasetConfig) -> SpotModel:
    """The spot model of the set's windows (:meth:`simulator.optics.ForwardModel.spot_model`)."""
    return config.forward_model.spot_model()


def generate(config: DatasetConfig, out_dir: str | Path, progress: bool = True, overwrite: bool = False) -> dict:
    """Write all shards, ``manifest.json`` and ``summary.json`` into ``out_dir``; return the summary.

    ``manifest.json`` depends only on the configuration (same seed, same bytes); timings go to
    ``summary.json``. The folder is checked and marked first (:mod:`simulator.dataset.manifest`): one
    holding another data set is refused unless ``overwrite`` (which deletes that set's files), the
    manifest says ``"complete": false`` until the last shard is written, and shards of an earlier set
    that the new manifest does not list are deleted at the end.
    """
    from tqdm import tqdm

    from .. import __version__

    out = Path(out_dir)
    identity = {"format": FORMAT, "software_version": __version__, "n": config.n, "seed": config.seed,
                "config": config.to_dict()}
    model = spot_model(config)  # checks the optics before the folder is touched
    prepare_folder(out, identity, overwrite)
    begin(out, identity, overwrite)
    splits = split_indices(config)
    files, stats = [], []
    t0 = time.perf_counter()
    bar = tqdm(total=config.n, desc="dataset", unit="spot", disable=not progress)
    for split in SPLITS:
        idx = splits[split]
        for k, lo in enumerate(range(0, idx.size, config.shard_size)):
            sl = idx[lo:lo + config.shard_size]
            arrays = make_samples(config, sl, model)
            name = f"{split}-{k:03d}.npz"
            digest = write_shard(out / name, arrays)
            files.append({"name": name, "split": split, "n": int(sl.size), "sha256": digest})
            stats.append({key: arrays[key] for key in ("snr_db", "signal_e", "energy_in_window",
                                                        "spot_rms_radius_px", "bias_xy", "peak_fraction")})
            bar.update(sl.size)
    bar.close()
    seconds = time.perf_counter() - t0
    manifest = {
        "format": "doublespot-dataset/1",
        "software_version": __version__,
        "n": config.n,
        "seed": config.seed,
        "split_sizes": config.split_sizes(),
        "split_rule": "seeded permutation of global indices (seed, salt 0x5B117); sample i uses SeedSequence([seed, i])",
        "config": config.to_dict(),
        "snr_definition": "peak SNR: 20 log10(S_peak / sqrt(S_peak + B + sigma_r^2)), see docs/noise.md",
        "units": {"windows": "photo-electrons (gain 1), float32", "truth_xy": "window px, x = column, y = row",
                  "seidel": "rad", "signal_e": "total e- of the spot over the whole plane",
                  "background_e": "e- per pixel", "read_noise_e": "e- rms"},
        "files": files,
    }
    summary = summarize({k: np.concatenate([s[k] for s in stats]) for k in stats[0]})
    summary.update({"generation_seconds": seconds, "spots_per_second": config.n / seconds,
                    "numerics": config.to_dict()["numerics"], "n": config.n})
    write_json_atomic(out / "summary.json", summary)
    finish(out, manifest)  # "complete": true, written last
    return summary


def _quantiles(x: np.ndarray) -> dict[str, float]:
    q = np.quantile(x, [0.0, 0.05, 0.5, 0.95, 1.0])
    return {"min": float(q[0]), "p5": float(q[1]), "median": float(q[2]), "p95": float(q[3]),
            "max": float(q[4]), "mean": float(np.mean(x))}


def summarize(arrays: dict[str, np.ndarray]) -> dict:
    """Spot sizes, energy in window, SNR and photon counts, and the CoG bias RMSE of a set of samples."""
    bias = arrays["bias_xy"]
    return {
        "spot_rms_radius_px": _quantiles(arrays["spot_rms_radius_px"]),
        "energy_in_window": _quantiles(arrays["energy_in_window"]),
        "snr_db": _quantiles(arrays["snr_db"]),
        "signal_e": _quantiles(arrays["signal_e"]),
        "peak_signal_e": _quantiles(arrays["signal_e"] * arrays["peak_fraction"]),
        "cog_bias_rmse_px": {"x": float(np.sqrt(np.mean(bias[:, 0] ** 2))),
                             "y": float(np.sqrt(np.mean(bias[:, 1] ** 2))),
                             "total": float(np.sqrt(np.mean((bias ** 2).sum(axis=1))))},
    }
