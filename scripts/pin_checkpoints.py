"""Pin the accuracy of every shipped network checkpoint on small committed fixtures.

    python scripts/pin_checkpoints.py            # writes tests/fixtures/pin-*.npz and pinned-accuracy.json

Two fixtures of 200 spots each, cut by the data-set generator (so they are the same spots as the data sets
the networks were evaluated on):

- ``pin-paper.npz``: the first 200 test spots of the paper's set (``doublespot dataset --n 50000 --seed 0``),
  for the checkpoints of the paper's design (``net-paper``, the paper design's ``net-notoken``);
- ``pin-ext.npz``: the first 200 test spots of the extended set (``--n 150000 --seed 1 --snr-db 5 45
  --background-range 0 50 --read-noise-range 0 10 --random-azimuth``), for those of the robust design
  (``net``, the robust design's ``net-notoken``).

Every ``*.pt`` file of ``estimator/net/checkpoints`` is pinned: the registered name's default checkpoint
under that name, any other file (e.g. ``net-paper-notoken.pt``, the paper design's ablation kept beside the
robust one) under its stem, run through the estimator that takes its kind of network.
``pinned-accuracy.json`` records each checkpoint's sha256 and its RMSE (px) and RMSE / CRLB on its fixture;
``tests/estimator/test_pinned_checkpoints.py`` recomputes them and fails when the RMSE moves by more than
5 %. Rerun this script only when a checkpoint is deliberately replaced.
"""
from __future__ import annotations

import argparse
import hashlib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests" / "fixtures"
N = 200

SETS = {
    "paper": dict(n=50_000, seed=0),
    "ext": dict(n=150_000, seed=1, snr_db_range=(5.0, 45.0), background_e_range=(0.0, 50.0),
                read_noise_e_range=(0.0, 10.0), random_azimuth=True),
}


def pins() -> dict[str, tuple[str, Path, str]]:
    """``{pin name: (estimator name, checkpoint path, fixture)}`` for every shipped checkpoint (module notes):
    the fixture is ``ext`` for the robust design, ``paper`` for the paper's."""
    from estimator.net.estimator import CHECKPOINT_DIR, DEFAULT_CHECKPOINTS
    from estimator.net.predict import NetPredictor

    defaults = {path: name for name, path in DEFAULT_CHECKPOINTS.items()}
    others = [path for path in sorted(CHECKPOINT_DIR.glob("*.pt")) if path not in defaults]
    out = {}
    for path in [*defaults, *others]:
        predictor = NetPredictor(path)
        robust = predictor.design == "robust"
        name = defaults.get(path) or ("net-notoken" if not predictor.condition else "net" if robust else "net-paper")
        out[defaults.get(path, path.stem)] = (name, path, "ext" if robust else "paper")
    return out


KEYS = ("windows", "seidel", "truth_xy", "signal_e", "background_e", "read_noise_e", "snr_db")


def make_fixture(name: str) -> dict[str, np.ndarray]:
    from simulator.dataset.config import DatasetConfig
    from simulator.dataset.generate import make_samples, split_indices

    config = DatasetConfig(**SETS[name])
    idx = split_indices(config)["test"][:N]
    samples = make_samples(config, idx)
    keys = KEYS + (("azimuth_rad",) if config.random_azimuth else ())
    return {k: samples[k] for k in keys} | {"index": idx}


def pinned_row(name: str, path: Path, fixture: dict[str, np.ndarray], config: dict) -> dict:
    import estimator
    from estimator.bound import crlb
    from simulator.dataset.config import DatasetConfig
    from simulator.dataset.generate import spot_model

    est = estimator.get(name, checkpoint=path)
    res = est.estimate(fixture["windows"], fixture["seidel"], azimuth_rad=fixture.get("azimuth_rad"))
    err = res.xy - fixture["truth_xy"]
    model = spot_model(DatasetConfig(**config))
    bound = crlb(fixture["seidel"], fixture["truth_xy"], fixture["signal_e"], fixture["background_e"],
                 fixture["read_noise_e"], model=model, azimuth_rad=fixture.get("azimuth_rad"))
    rmse = float(np.sqrt(np.mean((err ** 2).sum(axis=1))))
    crlb_px = float(np.sqrt(np.mean(bound.sigma_x ** 2 + bound.sigma_y ** 2)))
    return {"estimator": name, "checkpoint": path.name, "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
            "rmse_px": rmse, "crlb_px": crlb_px, "rmse_over_crlb": rmse / crlb_px}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.parse_args(argv)
    from simulator.io.atomic import atomic_write_json, atomic_write_npz

    FIXTURES.mkdir(parents=True, exist_ok=True)
    fixtures = {}
    for name in SETS:
        fixtures[name] = make_fixture(name)
        atomic_write_npz(FIXTURES / f"pin-{name}.npz", fixtures[name], compressed=True)
    record = {"format": "doublespot-pinned-accuracy/1", "command": "python scripts/pin_checkpoints.py",
            "n": N, "tolerance_relative": 0.05, "fixtures": {k: f"pin-{k}.npz" for k in SETS},
            "sets": {k: {kk: list(v) if isinstance(v, tuple) else v for kk, v in cfg.items()}
                     for k, cfg in SETS.items()},
            "estimators": {}}
    for key, (est_name, path, set_name) in pins().items():
        row = pinned_row(est_name, path, fixtures[set_name], SETS[set_name])
        record["estimators"][key] = {"fixture": set_name, **row}
        print(f"{key:18s} on pin-{set_name}: RMSE {row['rmse_px']:.4f} px, RMSE/CRLB {row['rmse_over_crlb']:.3f}")
    atomic_write_json(FIXTURES / "pinned-accuracy.json", record, indent=2)
    print(f"wrote {FIXTURES}/pin-*.npz and pinned-accuracy.json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
