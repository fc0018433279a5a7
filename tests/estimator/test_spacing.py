"""Spacing invariance: the statistics against hand computation, the simulated double-spot test's exactness
with the MLE, the bench path on a small rendered campaign (JSON keys, prior labels, skipped estimators)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import estimator
from estimator.spacing.bench import find_scene, priors_label, run_bench
from estimator.spacing.metrics import along_axis, pair_spacing, spacing_bound, spacing_stats
from estimator.spacing.roster import Optics, build_roster, takes_azimuth
from estimator.spacing.simulated import SimulatedConfig, make_sequence, run_simulated
from simulator.cli import main
from simulator.errors import InputError

SCENE = Path(__file__).resolve().parents[2] / "scenes" / "wedge-49px.toml"


def net_buildable() -> bool:
    """``net`` is registered and its shipped checkpoint loads (a failure, not a skip, when it does not)."""
    assert "net" in estimator.names(), "estimator 'net' is not registered"
    estimator.get("net")
    return True


def test_sd_and_rmse_match_hand_computation():
    measured = np.array([49.1, 48.9, 49.3, 49.0])
    true = np.array([49.0, 49.0, 49.1, 49.0])
    s = spacing_stats(measured, true)
    err = [0.1, -0.1, 0.2, 0.0]
    mean = (49.1 + 48.9 + 49.3 + 49.0) / 4
    assert s.rmse_px == pytest.approx(math.sqrt(sum(e * e for e in err) / 4), abs=1e-12)
    assert s.sd_px == pytest.approx(math.sqrt(sum((m - mean) ** 2 for m in measured) / 3), abs=1e-12)
    assert s.bias_px == pytest.approx(0.05, abs=1e-12)
    assert s.error_sd_px == pytest.approx(math.sqrt(sum((e - 0.05) ** 2 for e in err) / 3), abs=1e-12)
    assert s.n_frames == 4 and s.max_abs_error_px == pytest.approx(0.2, abs=1e-12)


def test_spacing_along_the_true_axis_and_as_distance():
    truth = np.array([[[0.0, 0.0], [3.0, 4.0]]])
    u = along_axis(truth)
    np.testing.assert_allclose(u, [[0.6, 0.8]], rtol=0, atol=1e-15)
    measured = np.array([[[0.0, 0.0], [3.0 + 0.6, 4.0 + 0.8 - 0.0]]])
    along, distance = pair_spacing(measured, u)
    np.testing.assert_allclose([along[0], distance[0]], [6.0, 6.0], rtol=0, atol=1e-12)
    # A perpendicular error changes the distance only at second order and the along-axis spacing not at all.
    along, distance = pair_spacing(np.array([[[0.0, 0.0], [3.0 - 0.08, 4.0 + 0.06]]]), u)
    assert along[0] == pytest.approx(5.0, abs=1e-12)
    assert distance[0] == pytest.approx(math.hypot(2.92, 4.06), abs=1e-12)


def test_spacing_bound_adds_both_spots_variances_along_the_axis():
    cf = np.array([[[0.01 ** 2, 0.0], [0.0, 0.5 ** 2]]] * 2)
    cr = np.array([[[0.02 ** 2, 0.0], [0.0, 0.5 ** 2]]] * 2)
    sigma, rms = spacing_bound(cf, cr, np.array([1.0, 0.0]))
    np.testing.assert_allclose(sigma, math.sqrt(0.01 ** 2 + 0.02 ** 2), rtol=1e-14)
    assert rms == pytest.approx(math.sqrt(0.01 ** 2 + 0.02 ** 2), rel=1e-14)


def test_bad_inputs_are_rejected_naming_them():
    with pytest.raises(ValueError, match="measured"):
        spacing_stats([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match="measured: 1 frames"):
        spacing_stats([1.0], [1.0])
    with pytest.raises(ValueError, match="displacement_px"):
        SimulatedConfig(displacement_px=20.0)
    with pytest.raises(ValueError, match="displacement = 'sine'"):
        SimulatedConfig(displacement="sine")
    with pytest.raises(ValueError, match="truth_pairs"):
        along_axis(np.zeros((1, 2, 2)))


def test_simulated_pair_moves_together_at_the_configured_spacing():
    """Both spots share the displacement; the true spacing is exactly spacing_px along +x in every frame;
    each window holds its spot within half a pixel of its centre."""
    config = SimulatedConfig(n_frames=5, noise=False, spacing_px=49.0, displacement_px=2.0)
    seq = make_sequence(config, np.random.default_rng(3))
    d = seq.truth[:, 1] - seq.truth[:, 0]
    np.testing.assert_allclose(d, np.tile([49.0, 0.0], (5, 1)), rtol=0, atol=1e-12)  # float64 rounding
    assert np.all(np.abs(seq.truth[:, 0] - [1000.0, 1000.0]) <= 2.0)
    assert np.all(np.abs(seq.local - 15.5) <= 0.5)
    np.testing.assert_allclose(seq.origins + seq.local, seq.truth.reshape(-1, 2), rtol=0, atol=1e-12)


def test_noiseless_simulated_test_gives_the_exact_spacing_with_the_mle():
    """Noiseless windows, exact priors, the MLE: spacing error below 1e-4 px in every frame (the float32
    model's rounding is ~1e-6 px)."""
    config = SimulatedConfig(n_frames=6, noise=False)
    roster = build_roster(config.model_optics, ["mle", "cog"])
    result, _ = run_simulated(config, np.random.default_rng(11), roster)
    mle = result.runs["mle"]
    assert np.max(np.abs(mle.along - result.true_along)) < 1e-4
    assert mle.stats.rmse_px < 1e-4 and mle.distance_stats.rmse_px < 1e-4
    assert result.runs["cog"].stats.rmse_px > 1e-3
    assert result.priors == "exact" and result.bound_px is None


def test_only_estimators_that_render_rotated_priors_take_the_azimuth():
    roster = build_roster(Optics(), ["mle", "cog", "gfit"])
    assert {n: takes_azimuth(e) for n, e in roster.estimators.items()} == {"cog": False, "gfit": False, "mle": True}


def test_net_is_skipped_cleanly_without_its_checkpoint(monkeypatch):
    import estimator.spacing.roster as roster_module

    real_build = roster_module.estimator.build

    def build(name, *args, **kwargs):
        if name == "net":
            raise FileNotFoundError("checkpoint 'nowhere/net.pt' not found")
        return real_build(name, *args, **kwargs)

    monkeypatch.setattr(roster_module.estimator, "build", build)
    roster = build_roster(Optics(), ["net", "cog"])
    assert list(roster.estimators) == ["cog"]
    assert "net" in roster.skipped and "checkpoint" in roster.skipped["net"]


def test_roster_options_reach_the_constructor_over_the_bench_defaults():
    roster = build_roster(Optics(read_noise_e=7.0), ["mle", "cog"], {"mle": {"max_iter": 5}})
    mle = roster.estimators["mle"]
    assert mle.max_iter == 5 and mle.read_noise_e == 7.0  # the option and the bench's optics, both kept
    with pytest.raises(ValueError, match="not among the estimators run"):
        build_roster(Optics(), ["cog"], {"mle": {"max_iter": 5}})
    with pytest.raises(ValueError, match="unknown"):
        build_roster(Optics(), ["cog"], {"nope": {"x": 1}})
    with pytest.raises(ValueError, match="accepted options"):
        build_roster(Optics(), ["mle"], {"mle": {"no_such_option": 1}})


def test_an_explicit_missing_checkpoint_is_an_error_not_a_skip(tmp_path):
    with pytest.raises(ValueError, match="net.checkpoint"):
        build_roster(Optics(), ["net"], {"net": {"checkpoint": str(tmp_path / "missing.pt")}})


def test_prior_labels():
    assert priors_label(0.01, False) == "perturbed 1%"
    assert priors_label(0.01, True) == "exact"
    assert priors_label(0.05, False) == "perturbed 5%"


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    """A 3-frame campaign of the 49 px bench rendered by the render command."""
    out = tmp_path_factory.mktemp("campaign") / "w49"
    assert main(["render", str(SCENE), "--frames", "3", "--out", str(out), "--quiet"]) == 0
    return out


def test_spacing_command_on_a_campaign_writes_the_report(campaign, tmp_path):
    out = tmp_path / "bench"
    assert main(["spacing", str(campaign), "--scene", str(SCENE), "--out", str(out), "--no-figures",
                 "--estimators", "cog,mle,net"]) == 0
    report = json.loads((out / "spacing.json").read_text())
    assert {"command", "machine", "paper_reference", "bench", "simulated", "seed"} <= set(report)
    assert "not measured here" in report["paper_reference"]["note"]
    seq = report["bench"]["wedge-49px"]
    assert seq["n_frames"] == 3 and seq["priors"] == "perturbed 1%" and seq["n_missed"] == 0
    for name in ("cog", "mle"):
        entry = seq["estimators"][name]
        assert {"sd_px", "rmse_px", "n_frames", "priors", "bound_px"} <= set(entry)
        assert entry["priors"] == "perturbed 1%" and entry["n_frames"] == 3
        assert entry["bound_px"] > 0
    assert seq["estimators"]["mle"]["prior_frame"] == "field frame + azimuth_rad"
    assert net_buildable() and "net" not in seq["skipped"] and "net" in seq["estimators"]


def test_option_chooses_the_network_checkpoint_and_is_recorded(campaign, tmp_path):
    assert net_buildable()
    from estimator.net.estimator import DEFAULT_CHECKPOINTS
    copy = tmp_path / "copy.pt"
    copy.write_bytes(DEFAULT_CHECKPOINTS["net"].read_bytes())
    common = ["spacing", str(campaign), "--scene", str(SCENE), "--no-figures", "--estimators", "cog,net"]
    assert main([*common, "--out", str(tmp_path / "a")]) == 0
    assert main([*common, "--out", str(tmp_path / "b"), "--option", f"net.checkpoint={copy}"]) == 0
    a, b = (json.loads((tmp_path / k / "spacing.json").read_text()) for k in "ab")
    assert a["estimator_options"] == {} and b["estimator_options"] == {"net": {"checkpoint": str(copy)}}
    assert f"--option net.checkpoint={copy}" in b["command"]
    ea, eb = a["bench"]["wedge-49px"]["estimators"]["net"], b["bench"]["wedge-49px"]["estimators"]["net"]
    assert ea["sd_px"] == eb["sd_px"] and ea["rmse_px"] == eb["rmse_px"]  # same weights, same frames, same priors


@pytest.mark.parametrize("option, message", [("net.checkpoint=/no/such.pt", "does not exist"),
                                             ("netcheckpoint", "must look like NAME.KEY=VALUE"),
                                             ("mle.max_iter=5", "not among the estimators run")])
def test_bad_option_is_refused_naming_it(campaign, tmp_path, capsys, option, message):
    out = tmp_path / "bad"
    assert main(["spacing", str(campaign), "--scene", str(SCENE), "--no-figures", "--estimators", "cog,net",
                 "--out", str(out), "--option", option]) == 2
    assert message in capsys.readouterr().err
    assert not (out / "spacing.json").exists()


def test_exact_priors_are_the_truth_and_perturbed_ones_are_about_one_percent_off(campaign):
    scene = find_scene(campaign, SCENE)
    roster = build_roster(Optics(), ["cog"])
    exact, f_exact = run_bench(campaign, scene, np.random.default_rng(0), exact_priors=True, roster=roster)
    pert, f_pert = run_bench(campaign, scene, np.random.default_rng(0), relative_error=0.01, roster=roster)
    assert exact.priors == "exact" and pert.priors == "perturbed 1%"
    np.testing.assert_array_equal(f_exact.priors, f_exact.truth_seidel)
    np.testing.assert_array_equal(f_exact.azimuth_rad, f_exact.truth_azimuth_rad)
    rel = f_pert.priors / f_pert.truth_seidel - 1.0
    assert 0.002 < np.sqrt(np.mean(rel ** 2)) < 0.03
    # Spots on the field's x axis: the calibration's azimuth is pi up to the pointing jitter's few mrad.
    assert np.all(np.abs(np.abs(f_pert.azimuth_rad) - math.pi) < 0.02)


def test_a_campaign_of_another_scene_version_is_refused(campaign, tmp_path):
    with pytest.raises(ValueError, match="SCENE_OR_DIR: the campaign"):
        find_scene(campaign, SCENE, ["laser.signal_e=1e6"])
    assert main(["spacing", str(campaign), "--scene", str(SCENE), "--set", "laser.signal_e=1e6",
                 "--out", str(tmp_path), "--no-figures"]) == 2


def test_finetune_report_puts_before_and_after_side_by_side(campaign, tmp_path):
    """scripts/finetune_report.py on a work folder laid out as scripts/finetune_bench.sh leaves it."""
    from script_module import load_script

    assert net_buildable()
    from estimator.net.estimator import DEFAULT_CHECKPOINTS

    module = load_script("finetune_report")
    work = tmp_path / "work"
    common = ["spacing", str(campaign), "--scene", str(SCENE), "--no-figures"]
    assert main([*common, "--estimators", "cog,net", "--out", str(work / "before")]) == 0
    with pytest.raises(FileNotFoundError, match="after: .*missing"):
        module.build(work)
    assert main([*common, "--estimators", "net", "--option", f"net.checkpoint={DEFAULT_CHECKPOINTS['net']}",
                 "--out", str(work / "after")]) == 0
    (work / "run").mkdir()
    log = [{"event": "start", "init_checkpoint": "net.pt", "init_val_rmse_px": 0.05, "device": "cpu",
            "config": {"lr": 1e-5, "epochs": 3, "warmup_epochs": 1, "patience": 2}},
           {"event": "epoch", "epoch": 0, "val_rmse_px": 0.04}, {"event": "epoch", "epoch": 1, "val_rmse_px": 0.03},
           {"event": "end", "reason": "epochs", "wall_s": 60.0}]
    (work / "run" / "train_log.jsonl").write_text("".join(json.dumps(r) + "\n" for r in log))
    (work / "dataset").mkdir()
    from simulator.dataset.model import FORMAT

    manifest = {"n": 6, "split_sizes": {"train": 4, "val": 2}, "campaigns": [{"scene_name": "wedge-49px", "seed": 1,
                                                                            "n_frames": 3, "n_used": 3}]}
    (work / "dataset" / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(InputError, match="format None"):  # read through Dataset.open: not a data set manifest
        module.build(work)
    manifest.update(format=FORMAT, complete=True, files=[], source="campaign")
    (work / "dataset" / "manifest.json").write_text(json.dumps(manifest))
    report = module.build(work)
    seq = report["sequences"]["wedge-49px"]
    before = json.loads((work / "before" / "spacing.json").read_text())["bench"]["wedge-49px"]["estimators"]
    # the same checkpoint before and after: identical numbers, and the other estimators carried over
    assert seq["net_before"] == seq["net_after"] and seq["net_before"]["sd_px"] == before["net"]["sd_px"]
    assert set(seq["others_before"]) == {"cog"} and seq["n_frames"] == 3
    assert report["training"]["best_val_rmse_px"] == 0.03 and report["training"]["best_epoch"] == 2
    md = module.markdown(report)
    assert "net (fine-tuned)" in md and "0.0500 px before" in md and "wedge-49px seed 1 (3 of 3 frames)" in md
    assert module.main([str(work), "--out", str(tmp_path / "docs")]) == 0
    assert json.loads((tmp_path / "docs" / "finetune-bench.json").read_text())["sequences"] == report["sequences"]


def test_simulated_cli_writes_its_report(tmp_path):
    """`doublespot spacing --simulated` end to end: the JSON report with the config's optics (the keys the
    report has always had, plus the forward model's noise and numerics) and one sequence per SNR."""
    out = tmp_path / "report"
    assert main(["spacing", "--simulated", "--sim-frames", "12", "--snr-db", "20", "--estimators", "cog,atcog",
                 "--no-figures", "--quiet", "--out", str(out)]) == 0
    report = json.loads((out / "spacing.json").read_text())
    optics = report["simulated"]["config"]["optics"]
    assert {"pixels_per_lambda_f_over_d", "w0_over_r", "window", "stop", "read_noise_e"} <= set(optics)
    assert optics["numerics"]["pupil_samples"] >= 64 and report["simulated"]["config"]["snr_db"] == [20.0]
    (seq,) = report["simulated"]["sequences"].values()
    assert seq["n_frames"] == 12 and set(seq["estimators"]) == {"cog", "atcog"}
    assert report["bench"] is None
