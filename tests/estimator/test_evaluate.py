"""The accuracy-versus-time evaluation: metrics against hand-computed values, SNR binning, the
below-the-bound check, the aberration conditions, the ``net`` estimators and ``doublespot evaluate``."""
from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import estimator
from estimator.base import Estimate, Estimator
from estimator.classic import weighted_centroid
from estimator.evaluate import metrics, runner
from estimator.evaluate.cli import parse_overrides
from estimator.evaluate.conditions import CONDITIONS, AberrationCondition, dataset_config, render_condition
from estimator.evaluate.report import PAPER_REFERENCE
from simulator.cli import main

# The paper's text is not part of the repository: the check below runs where DOUBLESPOT_PAPER names a copy.
PAPER = Path(os.environ.get("DOUBLESPOT_PAPER", ""))
ESTIMATOR_KEYS = {"rmse_px", "rmse_x_px", "rmse_y_px", "median_err_px", "p95_err_px", "bias_x_px", "bias_y_px",
                  "rmse_over_crlb", "rmse_over_crlb_ci95", "spots_per_s", "spots_per_s_single", "flags", "by_snr_bin"}
BIN_KEYS = {"snr_db_lo", "snr_db_hi", "n", "rmse_px", "crlb_px", "rmse_over_crlb", "rmse_over_crlb_ci95"}
FLAG_KEYS = {"no_signal", "fallback", "not_converged", "outside_window", "invalid", "out_of_range", "truncated",
             "misfit", "any"}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    """A tiny data set of the real format: 80 spots, 12 in the test split."""
    from simulator.dataset import DatasetConfig, generate

    out = tmp_path_factory.mktemp("ds")
    generate(DatasetConfig(n=80, seed=5, shard_size=80), out, progress=False)
    return out


def _tiny_run(dataset: Path, out: Path, condition: bool, design: str = "paper") -> Path:
    """A tiny network trained for one epoch on the tiny data set (as ``test_net.py``); its ``best.pt``."""
    import torch

    from estimator.net.model import NetConfig
    from estimator.net.train import TrainConfig, train

    torch.set_num_threads(1)
    train(TrainConfig(data_dir=str(dataset), out_dir=str(out), net=NetConfig(conv_channels=(4, 4, 8, 8, 8, 8),
                      head_widths=(16, 8), condition=condition, design=design,
                      **({"conv_dropout": 0.0, "head_dropout": 0.0} if design == "robust" else {})),
                      epochs=1, batch_size=16, lr=3e-3,
                      warmup_epochs=0.5, threads=1, progress=False))
    return out / "best.pt"


@pytest.fixture(scope="module")
def checkpoint(dataset, tmp_path_factory) -> Path:
    """A tiny conditioned network."""
    return _tiny_run(dataset, tmp_path_factory.mktemp("run"), True)


@pytest.fixture(scope="module")
def checkpoint_robust(dataset, tmp_path_factory) -> Path:
    """A tiny network of the robust design (``net``)."""
    return _tiny_run(dataset, tmp_path_factory.mktemp("run-robust"), True, "robust")


@pytest.fixture(scope="module")
def checkpoint_notoken(dataset, tmp_path_factory) -> Path:
    """The same tiny network without the condition token (the ablation)."""
    return _tiny_run(dataset, tmp_path_factory.mktemp("run-notoken"), False)


# ---------------------------------------------------------------------------------------------- metrics
def test_error_summary_matches_hand_computed_values():
    """Errors (3, 4) and (0, 0) px, bound 1 px per axis: distances 5 and 0."""
    s = metrics.error_summary([[3.0, 4.0], [0.0, 0.0]], [[1.0, 1.0], [1.0, 1.0]])
    assert s["n"] == 2
    assert s["rmse_px"] == pytest.approx(math.sqrt(12.5), rel=1e-15)
    assert s["rmse_x_px"] == pytest.approx(math.sqrt(4.5), rel=1e-15)
    assert s["rmse_y_px"] == pytest.approx(math.sqrt(8.0), rel=1e-15)
    assert s["median_err_px"] == pytest.approx(2.5, rel=1e-15)
    assert s["p95_err_px"] == pytest.approx(0.95 * 5.0, rel=1e-15)  # linear interpolation between 0 and 5
    assert (s["bias_x_px"], s["bias_y_px"]) == (1.5, 2.0)
    assert s["crlb_px"] == pytest.approx(math.sqrt(2.0), rel=1e-15)
    assert s["rmse_over_crlb"] == pytest.approx(2.5, rel=1e-15)
    # se = 0.5 sqrt(2 sum sigma^4) / sum sigma_r^2 = 0.5 sqrt(8) / 4
    assert s["rmse_over_crlb_se"] == pytest.approx(0.5 * math.sqrt(8.0) / 4.0, rel=1e-15)
    empty = metrics.error_summary(np.zeros((0, 2)), np.zeros((0, 2)))
    assert empty["n"] == 0 and empty["rmse_px"] is None and empty["rmse_over_crlb"] is None
    with pytest.raises(ValueError, match="sigma_xy"):
        metrics.error_summary([[1.0, 1.0]], [[1.0, 1.0], [1.0, 1.0]])


def test_ratio_interval_brackets_the_ratio_and_is_reproducible():
    """Gaussian errors at the bound: the interval holds the ratio, and its width is that of the efficient
    estimator's standard error (2 x 1.96 se within 25 %); the same spots give the same interval."""
    rng = np.random.default_rng(3)
    sig = rng.uniform(0.5, 2.0, size=(4000, 2))
    err = rng.normal(size=(4000, 2)) * sig
    s = metrics.error_summary(err, sig)
    lo, hi = s["rmse_over_crlb_ci95"]
    assert lo < s["rmse_over_crlb"] < hi
    assert hi - lo == pytest.approx(2 * 1.96 * s["rmse_over_crlb_se"], rel=0.25)
    assert metrics.error_summary(err, sig)["rmse_over_crlb_ci95"] == [lo, hi]
    assert metrics.error_summary(err[:1], sig[:1])["rmse_over_crlb_ci95"] is None
    assert metrics.error_summary(np.zeros((0, 2)), np.zeros((0, 2)))["rmse_over_crlb_ci95"] is None


def test_ratio_interval_is_wide_where_one_miss_carries_the_ratio():
    """999 spots at the bound and one miss with 1,000 times the squared error: the ratio is sqrt(2), but a
    resample leaves the miss out about a third of the time (ratio ~1) and holds it 3-4 times in the top
    2.5 % (ratio ~2-2.2); the efficient estimator's se knows nothing of this."""
    e2 = np.ones(1000)
    e2[0] = 1000.0
    s2 = np.ones(1000)
    lo, hi = metrics.ratio_interval(e2, s2)
    assert lo < 1.02 and hi > 1.9
    assert metrics.ratio_interval(np.ones(1000), s2) == pytest.approx([1.0, 1.0])
    assert metrics.ratio_interval(e2, np.full(1000, np.inf)) is None
    with pytest.raises(ValueError, match="resamples"):
        metrics.ratio_interval(e2, s2, resamples=5)
    with pytest.raises(ValueError, match="shapes"):
        metrics.ratio_interval(e2, s2[:10])


def test_snr_binning_covers_every_spot_exactly_once():
    rng = np.random.default_rng(0)
    snr = np.concatenate([rng.uniform(-5.0, 40.0, 5000), metrics.SNR_EDGES_DB])
    idx = metrics.snr_bin_index(snr)
    assert idx.shape == snr.shape and idx.min() >= 0 and idx.max() <= 4
    edges = metrics.SNR_EDGES_DB
    # half-open bins [lo, hi), the last one closed; outside values go to the end bins
    assert metrics.snr_bin_index(np.array(edges)).tolist() == [0, 1, 2, 3, 4, 4]
    inside = (snr >= edges[0]) & (snr <= edges[-1])
    lo, hi = np.array(edges)[idx], np.array(edges)[idx + 1]
    assert np.all((snr[inside] >= lo[inside]) & ((snr[inside] < hi[inside]) | (snr[inside] == edges[-1])))
    rows = metrics.by_snr_bin(np.zeros((snr.size, 2)), np.ones((snr.size, 2)), snr)
    assert sum(r["n"] for r in rows) == snr.size
    assert sum(r["n_outside_range"] for r in rows) == int(np.count_nonzero(~inside))
    assert [r["n_outside_range"] > 0 for r in rows] == [True, False, False, False, True]
    with pytest.raises(ValueError, match="snr_db"):
        metrics.snr_bin_index(np.array([10.0, np.nan]))
    with pytest.raises(ValueError, match="edges"):
        metrics.snr_bin_index(snr, edges=(5.0, 5.0, 10.0))


def test_below_crlb_flags_a_too_good_estimator_and_not_an_efficient_one():
    """Synthetic errors, 5 bins x 2000 spots with per-axis bound 0.1..0.5 px: Gaussian errors of exactly
    the bound (an efficient estimator) pass; errors of 0.8 times the bound are flagged in every bin."""
    rng = np.random.default_rng(1)
    snr = rng.uniform(5.0, 30.0, 10_000)
    sigma = np.repeat((0.1 + 0.4 * (30.0 - snr) / 25.0)[:, None], 2, axis=1)
    efficient = sigma * rng.standard_normal(sigma.shape)
    assert metrics.find_below_crlb(metrics.by_snr_bin(efficient, sigma, snr), "efficient") == []
    too_good = 0.8 * sigma * rng.standard_normal(sigma.shape)
    found = metrics.find_below_crlb(metrics.by_snr_bin(too_good, sigma, snr), "too good")
    assert [f["snr_db_lo"] for f in found] == [5.0, 10.0, 15.0, 20.0, 25.0]
    assert all(f["where"] == "too good" and 0.75 < f["rmse_over_crlb"] < 0.85 for f in found)


def test_pareto_front_keeps_only_undominated_points():
    points = {"fast": (3.0, 5.0), "slow_good": (0.2, 3e4), "dominated": (3.5, 10.0), "tie_worse": (3.0, 6.0),
              "mid": (1.0, 100.0), "nan": (float("nan"), 1.0)}
    assert metrics.pareto_front(points) == ["fast", "mid", "slow_good"]


# ------------------------------------------------------------------------------------------- conditions
def test_eighteen_named_conditions_ten_pure_and_eight_mixtures():
    assert len(CONDITIONS) == 18 and len({c.name for c in CONDITIONS}) == 18
    nonzero = [sum(v != 0 for v in c.seidel_rad) for c in CONDITIONS]
    assert nonzero.count(1) == 10 and all(k >= 2 for k in nonzero[10:])
    pure = {(c.seidel_rad.index(max(c.seidel_rad)), max(c.seidel_rad)) for c in CONDITIONS[:10]}
    assert pure == {(k, s) for k in range(5) for s in (2 * math.pi, 4 * math.pi)}
    with pytest.raises(ValueError, match="seidel_rad"):
        AberrationCondition("bad", (0.0, float("nan"), 0.0, 0.0, 0.0))


def test_condition_spots_are_the_data_set_code_with_a_fixed_seidel_vector(dataset):
    """Given a sample's own drawn Seidel vector, render_condition reproduces the data set's shard exactly
    (same windows, truth, SNR and labels, bit for bit): the conditions reuse make_samples."""
    from simulator.dataset import load_split

    config = dataset_config(json.loads((dataset / "manifest.json").read_text())["config"])
    test = load_split(dataset, "test")
    k = 3
    cond = AberrationCondition("sample", tuple(test["seidel"][k]))
    again = render_condition(config, cond, test["index"][k:k + 1])
    for key in ("windows", "truth_xy", "seidel", "snr_db", "signal_e", "cog_xy", "bias_xy"):
        np.testing.assert_array_equal(again[key][0], test[key][k], err_msg=key)


# ---------------------------------------------------------------------------------------------- the net
def test_net_without_checkpoint_raises_file_not_found_naming_path_and_command(tmp_path):
    missing = tmp_path / "nothing" / "net.pt"
    with pytest.raises(FileNotFoundError, match=re.escape(str(missing))) as err:
        estimator.get("net", checkpoint=missing)
    assert "doublespot train" in str(err.value)
    with pytest.raises(FileNotFoundError, match="--no-condition"):
        estimator.get("net-notoken", checkpoint=missing)
    built, skipped = runner.build_estimators(["cog", "net"], {}, {"net": {"checkpoint": str(missing)}})
    assert list(built) == ["cog"] and str(missing) in skipped["net"]


def test_net_registration_does_not_import_torch():
    code = "import sys, estimator; n = estimator.names(); assert 'net' in n and 'net-notoken' in n, n; " \
           "assert 'torch' not in sys.modules, 'torch imported'"
    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(__file__).resolve().parents[2])


def test_paper_net_returns_cog_minus_predicted_bias(dataset, checkpoint):
    """Through the interface: xy = CoG + origin - bias(window, prior) to 1e-12 px at frame coordinates of
    ~1e3 px; batch of one equals the batch; a conditioned checkpoint is refused as net-notoken."""
    from simulator.dataset import load_split

    test = load_split(dataset, "test")
    est = estimator.get("net-paper", checkpoint=checkpoint)
    origins = np.tile([1500.0, 733.0], (test["windows"].shape[0], 1))
    result = est.estimate(test["windows"], test["seidel"], origins)
    cog, _ = weighted_centroid(test["windows"].astype(np.float64))
    np.testing.assert_allclose(cog, test["cog_xy"], rtol=0, atol=1e-12)
    bias = est.predictor.predict_bias(test["windows"], test["seidel"])
    assert np.abs(bias).max() > 1e-3  # the correction is not trivially zero
    np.testing.assert_allclose(result.xy, cog + origins - bias, rtol=0, atol=1e-12)
    assert result.sigma_xy is None and result.xy.dtype == np.float64
    one = est(test["windows"][2:3], test["seidel"][2:3], origins[2:3])
    np.testing.assert_allclose(one, result.xy[2:3], rtol=0, atol=1e-5)
    with pytest.raises(ValueError, match="condition token"):
        estimator.get("net-notoken", checkpoint=checkpoint)


# ---------------------------------------------------------------------------------------- the command
@pytest.fixture
def restore_drjit_threads():
    """``--threads`` sets the process-wide Dr.Jit thread count; put it back for the other tests."""
    from simulator.backend import drjit_llvm

    drjit_llvm()
    import drjit

    before = drjit.thread_count()
    yield
    drjit.set_thread_count(before)


def test_evaluate_quick_writes_every_key_for_every_available_estimator(dataset, checkpoint, checkpoint_notoken,
                                                                        checkpoint_robust, tmp_path, capsys,
                                                                        restore_drjit_threads):
    out = tmp_path / "bench"
    assert main(["evaluate", "--data", str(dataset), "--split", "test", "--quick", "--conditions-n", "2",
                 "--set", f"net.checkpoint={checkpoint_robust}", "--set", f"net-paper.checkpoint={checkpoint}",
                 "--set", f"net-notoken.checkpoint={checkpoint_notoken}",
                 "--threads", "1", "--out", str(out)]) == 0
    report = json.loads((out / "accuracy-vs-time.json").read_text())
    available = set(estimator.names())
    assert set(report["estimators"]) == available and {"net", "net-paper", "net-notoken"} <= available
    assert report["skipped"] == {}
    n = report["data"]["n"]
    assert n == 12 and report["data"]["split"] == "test" and len(report["data"]["manifest_sha256"]) == 64
    for name, row in report["estimators"].items():
        assert ESTIMATOR_KEYS <= set(row), name
        assert set(row["flags"]) == FLAG_KEYS
        assert len(row["by_snr_bin"]) == 5 and sum(b["n"] for b in row["by_snr_bin"]) == n
        assert all(BIN_KEYS <= set(b) for b in row["by_snr_bin"])
        assert row["spots_per_s"] > 0 and row["spots_per_s_single"] > 0
    assert {"cpu_model", "cores", "torch_threads", "drjit_threads", "load_average"} <= set(report["machine"])
    assert report["machine"]["drjit_threads"] == 1 and report["machine"]["torch_threads"] == 1
    assert report["threads"] == 1 and report["command"].startswith("doublespot evaluate --data")
    assert isinstance(report["below_crlb"], list) and set(report["pareto_front"]) <= available
    sens = report["prior_sensitivity"]["estimators"]
    assert set(sens) == {"mle", "net", "net-paper", "net-notoken", "atcog-mc", "windowed-mc", "gfit-mc"}
    assert all(set(v) == {"exact", "gamma=0.05", "gamma=0.1", "gamma=0.2", "zero"} for v in sens.values())
    # the network without the condition token cannot depend on the prior: one RMSE in every column
    assert len({row["rmse_px"] for row in sens["net-notoken"].values()}) == 1
    assert len({row["rmse_px"] for row in sens["net"].values()}) > 1
    assert len({row["rmse_px"] for row in sens["net-paper"].values()}) > 1
    # the robust net reports its own sigma, so its rows carry the coverage; the paper's network has none
    assert 0.0 <= report["estimators"]["net"]["coverage_1sigma"] <= 1.0
    assert all("coverage_1sigma" in b for b in report["estimators"]["net"]["by_snr_bin"])
    assert "coverage_1sigma" not in report["estimators"]["net-paper"]
    abl = report["ablation"]
    assert abl["estimators"] == ["net-paper", "net-notoken"] and len(abl["by_snr_bin"]) == 5
    assert abl["overall"]["net-paper"]["rmse_px"] == report["estimators"]["net-paper"]["rmse_px"]
    assert abl["overall"]["rmse_ratio_without_over_with"] == pytest.approx(
        report["estimators"]["net-notoken"]["rmse_px"] / report["estimators"]["net-paper"]["rmse_px"])
    assert abl["subset"]["net-paper zero prior"] == sens["net-paper"]["zero"]
    assert abl["subset"]["net-notoken"] == sens["net-notoken"]["exact"]
    conds = report["conditions"]["conditions"]
    assert len(conds) == 18 and all(set(c["estimators"]) == available and c["n"] == 2 for c in conds)
    md = (out / "accuracy-vs-time.md").read_text()
    assert "Reported by the paper, not reproduced here" in md and "Pareto front" in md
    assert "## The condition token (ablation)" in md
    ci = report["estimators"]["net"]["rmse_over_crlb_ci95"]
    assert ci[0] <= report["estimators"]["net"]["rmse_over_crlb"] <= ci[1]
    assert f"| net | {report['estimators']['net']['rmse_over_crlb']:.2f} ({ci[0]:.2f}-{ci[1]:.2f}) |" in md
    for stem in ("pareto", "kde", "cdf", "snr"):
        assert (out / f"accuracy-vs-time-{stem}.png").stat().st_size > 1000
    assert "wrote" in capsys.readouterr().out


class _Oracle(Estimator):
    """Returns the truth of windows it was shown: an estimator that must be caught below the bound."""

    def __init__(self, windows: np.ndarray, truth: np.ndarray) -> None:
        self._truth = {w.astype(np.float64).tobytes(): t for w, t in zip(windows, truth)}

    def _estimate_local(self, windows, priors):
        xy = np.array([self._truth.get(w.tobytes(), (15.5, 15.5)) for w in windows], dtype=np.float64)
        return Estimate(xy, None, np.zeros(windows.shape[0], dtype=np.uint8))


def test_evaluate_reports_an_estimator_below_the_bound_loudly(dataset, tmp_path, capsys, monkeypatch):
    from simulator.dataset import load_split

    test = load_split(dataset, "test")
    oracle = _Oracle(test["windows"], test["truth_xy"])
    monkeypatch.setattr(runner, "build_estimators", lambda names, config, options: ({"oracle": oracle}, {}))
    out = tmp_path / "bench"
    assert main(["evaluate", "--data", str(dataset), "--quick", "--conditions-n", "0", "--no-figures",
                 "--out", str(out)]) == 0
    report = json.loads((out / "accuracy-vs-time.json").read_text())
    assert report["estimators"]["oracle"]["rmse_px"] == 0.0
    # 12 spots: only a bin with several spots of similar bound is significant at 3 sigma, which suffices
    assert report["below_crlb"] and all(b["where"].startswith("oracle: ") for b in report["below_crlb"])
    assert all(b["rmse_over_crlb"] == 0.0 < b["threshold"] for b in report["below_crlb"])
    assert "BELOW THE CRAMER-RAO BOUND" in capsys.readouterr().out
    assert "WARNING: results below the Cramer-Rao bound" in (out / "accuracy-vs-time.md").read_text()


def test_ablation_needs_both_networks():
    row = {"n": 4, "rmse_px": 0.5, "crlb_px": 0.25, "rmse_over_crlb": 2.0,
           "by_snr_bin": [{"snr_db_lo": 5.0, "snr_db_hi": 10.0, "n": 4, "rmse_px": 0.5, "crlb_px": 0.25,
                           "rmse_over_crlb": 2.0}]}
    with_token, without = runner.ABLATION
    assert runner.ablation({with_token: row}, {}) is None
    worse = {**row, "rmse_px": 1.0, "rmse_over_crlb": 4.0}
    worse["by_snr_bin"] = [{**row["by_snr_bin"][0], "rmse_px": 1.0, "rmse_over_crlb": 4.0}]
    # the shipped net-notoken is the paper's design without the token: it is paired with net-paper
    assert runner.ABLATION == ("net-paper", "net-notoken")
    assert runner.ablation({"net": row, without: worse}, {}) is None
    both = runner.ablation({with_token: row, without: worse}, {})
    assert both["overall"]["rmse_ratio_without_over_with"] == 2.0 and "subset" not in both
    assert both["by_snr_bin"][0]["net-notoken"] == {"rmse_px": 1.0, "rmse_over_crlb": 4.0}


def test_set_overrides_parse_json_values_and_reject_malformed_ones():
    assert parse_overrides(["net.checkpoint=a/b.pt", "mle.max_iter=60", "tcog.fraction=0.2"]) == {
        "net": {"checkpoint": "a/b.pt"}, "mle": {"max_iter": 60}, "tcog": {"fraction": 0.2}}
    with pytest.raises(ValueError, match="NAME.KEY=VALUE"):
        parse_overrides(["checkpoint=a.pt"])


def test_unknown_estimator_name_is_a_clear_error(dataset):
    with pytest.raises(ValueError, match="unknown.*'nope'.*known"):
        runner.build_estimators(["cog", "nope"], {}, {})


@pytest.mark.skipif(not os.environ.get("DOUBLESPOT_PAPER") or not PAPER.is_file(),
                    reason="DOUBLESPOT_PAPER does not name the paper's text")
def test_paper_reference_numbers_are_quoted_from_the_paper():
    text = PAPER.read_text()
    for _, value, _ in PAPER_REFERENCE:
        for number in re.findall(r"\d+\.\d+", value):
            assert number in text, number
