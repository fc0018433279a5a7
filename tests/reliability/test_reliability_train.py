"""A finished training run is never trained into by accident: ``train`` refuses a run folder unless
``--resume`` (same data set, by its manifest hash) or ``--overwrite`` (which clears the old run only once
the new one has passed its checks)."""
from __future__ import annotations

import json

import numpy as np
from reliability_helpers import TRAIN_ARGS, copy, fails, snapshot, succeeds

from simulator.dataset.shards import write_shard


def _events(run):
    return [json.loads(line)["event"] for line in (run / "train_log.jsonl").read_text().splitlines()]


def test_a_finished_run_is_refused_without_resume_or_overwrite(capsys, dataset, finished_run, tmp_path):
    run = copy(finished_run, tmp_path / "run")
    before = snapshot(run)
    fails(capsys, ["train", "--data", dataset, "--out", run, *TRAIN_ARGS], str(run),
          "holds a training run (last.pt, best.pt, train_log.jsonl, curves.png)", "--resume", "--overwrite")
    assert snapshot(run) == before


def test_overwrite_clears_the_old_run_first(capsys, dataset, finished_run, tmp_path):
    run = copy(finished_run, tmp_path / "run")
    assert _events(run) == ["start", "epoch", "end"]
    succeeds(capsys, ["train", "--data", dataset, "--out", run, "--overwrite", *TRAIN_ARGS])
    assert _events(run) == ["start", "epoch", "end"]  # one run's log, not two appended


def test_resume_with_another_data_set_is_an_error(capsys, other_dataset, finished_run, tmp_path):
    run = copy(finished_run, tmp_path / "run")
    before = snapshot(run)
    fails(capsys, ["train", "--data", other_dataset, "--out", run, "--resume", "--no-progress"],
          f"--data '{other_dataset}'", "is not the data set the run", "was trained on")
    assert snapshot(run) == before


def test_resume_and_overwrite_together_and_resume_without_a_run(capsys, dataset, finished_run, tmp_path):
    run = copy(finished_run, tmp_path / "run")
    before = snapshot(run)
    fails(capsys, ["train", "--data", dataset, "--out", run, "--resume", "--overwrite"], "--resume and --overwrite")
    assert snapshot(run) == before
    fails(capsys, ["train", "--data", dataset, "--out", tmp_path / "empty", "--resume"],
          "last.pt' does not exist", "no run to resume")
    (tmp_path / "file").write_text("x")
    fails(capsys, ["train", "--data", dataset, "--out", tmp_path / "file"], "is a file, not a run folder")


def test_overwrite_with_a_bad_data_set_keeps_the_old_run(capsys, dataset, finished_run, tmp_path):
    run, data = copy(finished_run, tmp_path / "run"), copy(dataset, tmp_path / "ds")
    with np.load(data / "val-000.npz") as z:
        arrays = {k: z[k] for k in z.files}
    arrays["bias_xy"] = -arrays["bias_xy"]
    write_shard(data / "val-000.npz", arrays)
    before = snapshot(run)
    fails(capsys, ["train", "--data", data, "--out", run, "--overwrite", *TRAIN_ARGS], "val-000.npz", "sha256")
    assert snapshot(run) == before


def test_resume_continues_from_last_pt_with_its_optimizer_and_rng_states(capsys, dataset, tmp_path):
    run = tmp_path / "run"
    args = ["--epochs", "2", "--batch", "8", "--limit", "8", "--threads", "1", "--no-progress"]
    succeeds(capsys, ["train", "--data", dataset, "--out", run, *args, "--max-minutes", "0.00001"])
    assert _events(run) == ["start", "epoch", "end"]  # stopped by the budget after one epoch
    succeeds(capsys, ["train", "--data", dataset, "--out", run, "--resume", "--no-progress", "--threads", "1"])
    assert _events(run) == ["start", "epoch", "end", "resume", "epoch", "end"]
