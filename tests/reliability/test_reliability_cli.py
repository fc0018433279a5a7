"""One error convention for every command: a bad command line or bad input is one line
``doublespot COMMAND: error: ...`` naming the argument, field or file, exit status 2, and nothing written;
``--debug`` adds the traceback. Arguments are checked before any long work."""
from __future__ import annotations

import numpy as np
import pytest
from reliability_helpers import ROOT, SCENE_49, fails, snapshot

from simulator.cli import main


@pytest.mark.parametrize("argv, needles", [
    ([], ["the following arguments are required: COMMAND"]),
    (["nope"], ["invalid choice: 'nope'"]),
    (["dataset"], ["required: --out"]),
    (["dataset-from-campaign"], ["required: CAMPAIGN_DIR, --out"]),
    (["train", "--out", "x"], ["required: --data"]),
    (["export-onnx", "--out", "x.onnx"], ["required: --checkpoint"]),
    (["evaluate"], ["required: --data"]),
    (["trace"], ["required: scene"]),
    (["render", str(SCENE_49)], ["required: --out"]),
    (["preview", "f.exr"], ["required: --out"]),
    (["spacing", "--frames", "two"], ["argument --frames: invalid int value: 'two'"]),
    (["model-info", "--bogus"], ["unrecognized arguments: --bogus"]),
])
def test_every_command_reports_a_bad_command_line_in_one_line(capsys, argv, needles):
    line = fails(capsys, argv, *needles)
    assert "--help" in line  # and says where the usage is


@pytest.mark.parametrize("option, needle", [
    (["--n", "2"], "n = 2: must be an integer in [3, 10000000]"),
    (["--n", "abc"], "argument --n: invalid int value: 'abc'"),
    (["--seed", "-1"], "seed = -1: must be an integer >= 0"),
    (["--snr-db", "30", "5"], "snr_db_range"),
    (["--translation", "16"], "translation_px"),
    (["--seidel-range", "nan"], "seidel_range_rad"),
    (["--read-noise-e", "-1"], "read_noise_e"),
    (["--background-e", "-2"], "background_e"),
    (["--window", "2"], "window = 2: must be an integer in [4, 512]"),
    (["--shard-size", "0"], "shard_size"),
    (["--pupil-samples", "3"], "pupil_samples"),
    (["--subpixel", "0"], "subpixel"),
    (["--dtype", "float16"], "argument --dtype: invalid choice: 'float16'"),
    (["--pixels-per-lambda-f-over-d", "0"], "pixels_per_lambda_f_over_d"),
    (["--w0-over-r", "-1"], "w0_over_r"),
])
def test_dataset_refuses_bad_settings_before_writing_anything(capsys, tmp_path, option, needle):
    out = tmp_path / "ds"
    fails(capsys, ["dataset", "--out", out, "--no-progress", *option], needle)
    assert not out.exists()


def test_evaluate_checks_names_and_options_before_the_bound(capsys, dataset, tmp_path, monkeypatch):
    import estimator.evaluate.runner as runner

    def no_bound(*args, **kwargs):
        raise AssertionError("the bound was computed before the estimator names were checked")

    monkeypatch.setattr(runner, "bound_at_truth", no_bound)
    out = tmp_path / "ev"
    fails(capsys, ["evaluate", "--data", dataset, "--estimators", "cog,nope", "--out", out],
          "estimators: unknown ['nope']")
    fails(capsys, ["evaluate", "--data", dataset, "--estimators", "cog", "--set", "mle.max_iter=60", "--out", out],
          "options for ['mle']: not among the estimators run (cog)")
    fails(capsys, ["evaluate", "--data", dataset, "--estimators", "cog,mle", "--set", "mle.max_iter=0", "--out", out],
          "max_iter = 0: must be an integer in [1, 10000]")
    fails(capsys, ["evaluate", "--data", dataset, "--estimators", "mle", "--set", "mle.bogus=1", "--out", out],
          "options for 'mle'", "bogus")
    assert not out.exists()  # not even the folder


@pytest.mark.parametrize("argv, needles", [
    (["--set", "netcheckpoint"], ["--set: 'netcheckpoint' must look like NAME.KEY=VALUE"]),
    (["--quick", "--quick-n", "0"], ["quick_n = 0: must be an integer >= 1"]),
    (["--split", "holdout"], ["argument --split: invalid choice: 'holdout'"]),
    (["--conditions-n", "-1"], ["conditions_n = -1: must be an integer >= 0"]),
])
def test_evaluate_refuses_bad_options(capsys, dataset, tmp_path, argv, needles):
    fails(capsys, ["evaluate", "--data", dataset, "--estimators", "cog", "--out", tmp_path / "ev", *argv], *needles)
    assert not (tmp_path / "ev" / "accuracy-vs-time.json").exists()


def test_evaluate_with_an_out_that_is_a_file_fails_at_once(capsys, dataset, tmp_path):
    blocker = tmp_path / "report"
    blocker.write_text("not a folder")
    fails(capsys, ["evaluate", "--data", dataset, "--estimators", "cog", "--out", blocker],
          f"--out '{blocker}' is a file, not a folder")
    fails(capsys, ["evaluate", "--data", dataset, "--estimators", "cog", "--out", blocker / "sub"],
          f"lies below '{blocker}', which is a file")
    assert blocker.read_text() == "not a folder"


@pytest.mark.parametrize("argv, needle", [
    (["--epochs", "0"], "TrainConfig.epochs = 0: must be an integer >= 1"),
    (["--lr", "2"], "TrainConfig.lr = 2.0: must be a finite real number in (0, 1)"),
    (["--batch", "0"], "TrainConfig.batch_size = 0"),
    (["--init", "nowhere.pt"], "TrainConfig.init_checkpoint = 'nowhere.pt': no such file"),
])
def test_train_refuses_bad_options_before_creating_the_run(capsys, dataset, tmp_path, argv, needle):
    out = tmp_path / "run"
    fails(capsys, ["train", "--data", dataset, "--out", out, "--no-progress", *argv], needle)
    assert not out.exists()


def test_train_names_a_missing_or_foreign_data_folder(capsys, tmp_path, campaign):
    fails(capsys, ["train", "--data", tmp_path / "nowhere", "--out", tmp_path / "run"], "nowhere", "does not exist")
    fails(capsys, ["train", "--data", campaign, "--out", tmp_path / "run"], "manifest.json",
          "format 'doublespot.campaign'", "not a data set manifest")
    assert not (tmp_path / "run").exists()


def test_export_onnx_refuses_bad_options(capsys, tmp_path):
    fails(capsys, ["export-onnx", "--checkpoint", tmp_path / "x.pt", "--out", tmp_path / "m.onnx",
                   "--check-windows", "-1"], "--check-windows = -1: must be >= 0")
    fails(capsys, ["export-onnx", "--checkpoint", tmp_path / "x.pt", "--out", tmp_path / "m.onnx"],
          "x.pt", "no such file")
    assert not (tmp_path / "m.onnx").exists()


def test_trace_names_a_missing_file_a_binary_scene_and_a_bad_override(capsys, tmp_path):
    fails(capsys, ["trace", tmp_path / "nowhere.toml"], "nowhere.toml")
    binary = tmp_path / "binary.toml"
    binary.write_bytes(bytes(range(128, 256)) * 8)
    fails(capsys, ["trace", binary], "binary.toml", "is not a TOML text file")
    fails(capsys, ["trace", SCENE_49, "--set", "wedge.angle_urad=-3"], "wedge.angle_urad")


def test_render_refuses_a_bad_frame_count_before_rendering(capsys, tmp_path):
    out = tmp_path / "c"
    fails(capsys, ["render", SCENE_49, "--frames", "0", "--out", out], "--frames=0")
    assert not (out / "frame_000000.exr").exists()


def test_preview_names_a_missing_and_a_truncated_frame(capsys, tmp_path, campaign):
    fails(capsys, ["preview", tmp_path / "missing.exr", "--out", tmp_path / "a.png"], "missing.exr")
    cut = tmp_path / "cut.exr"
    cut.write_bytes((campaign / "frame_000000.exr").read_bytes()[:100_000])
    fails(capsys, ["preview", cut, "--out", tmp_path / "a.png"], "cut.exr", "truncated or corrupt")
    assert not (tmp_path / "a.png").exists()


def test_spacing_names_a_target_that_is_neither_folder_nor_scene(capsys, tmp_path):
    fails(capsys, ["spacing", tmp_path / "nowhere", "--out", tmp_path / "out", "--no-figures"],
          "SCENE_OR_DIR", "nowhere", "neither a campaign folder nor a scene file")
    assert not (tmp_path / "out").exists()


def test_spacing_outside_the_repository_root_names_scene(capsys, tmp_path, campaign, monkeypatch):
    monkeypatch.chdir(tmp_path)
    before = snapshot(campaign)
    fails(capsys, ["spacing", campaign, "--estimators", "cog", "--out", tmp_path / "out", "--no-figures"],
          "wedge-49px", "pass --scene PATH")
    assert snapshot(campaign) == before and not (tmp_path / "out" / "spacing.json").exists()


def test_debug_adds_the_traceback(capsys, tmp_path):
    capsys.readouterr()
    assert main(["--debug", "dataset", "--n", "2", "--out", str(tmp_path / "ds")]) == 2
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err
    assert err.strip().splitlines()[-1] == "doublespot dataset: error: n = 2: must be an integer in [3, 10000000]"
    assert main(["dataset", "--n", "2", "--out", str(tmp_path / "ds"), "--debug"]) == 2  # after the command too
    assert "Traceback" in capsys.readouterr().err


def test_an_unexpected_exception_is_not_disguised(monkeypatch, tmp_path):
    """Only expected failures become one line; a bug keeps its traceback (exit status 1 from Python)."""
    import simulator.dataset.cli as cli

    def broken(args):
        raise RuntimeError("a bug")

    monkeypatch.setattr(cli, "run", broken)
    with pytest.raises(RuntimeError, match="a bug"):
        main(["dataset", "--out", str(tmp_path / "ds")])


def test_misleading_messages_now_name_the_real_cause():
    """A spot centre far outside the window, a 3 x 3 window for a border-background estimator."""
    import estimator
    from simulator.optics import SamplingError, SpotModel

    model = SpotModel(1.5, 0.4, window=32)
    with pytest.raises(SamplingError, match=r"centre \(200, 15\) px lies 168 px outside the window") as info:
        model(np.zeros((1, 5)), np.array([[200.0, 15.0]]))
    assert "reduce the aberrations" not in str(info.value)  # there are none
    for name in ("atcog", "windowed", "gfit"):
        with pytest.raises(ValueError, match=r"^windows: 3 x 3 px is too small .* at least 5 x 5 px"):
            estimator.get(name)(np.ones((1, 3, 3)))
    assert ROOT.is_dir()
