"""Checkpoints are read with ``torch.load(weights_only=True)``: nothing in a file runs, and a corrupt,
truncated or foreign file, or a folder, is an error naming the path; the shipped checkpoints and a
training run's ``last.pt`` (optimizer and RNG states) still load."""
from __future__ import annotations

from pathlib import Path

import pytest
import torch
from reliability_helpers import ROOT, fails

import estimator
from estimator.net.checkpoint import CHECKPOINT_FORMAT, load_checkpoint
from simulator.errors import InputError


class _Runs:
    """Unpickling this would run ``exec`` (write a marker file)."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return exec, (f"open({str(self.marker)!r}, 'w').write('ran')",)


def test_a_checkpoint_that_would_run_code_is_refused_and_runs_nothing(tmp_path):
    marker = tmp_path / "ran.txt"
    path = tmp_path / "evil.pt"
    torch.save({"format": CHECKPOINT_FORMAT, "payload": _Runs(marker)}, path)
    with pytest.raises(InputError, match=r"evil\.pt' holds objects a checkpoint never holds \(GLOBAL .*exec\)"):
        load_checkpoint(path)
    assert not marker.exists()


@pytest.mark.parametrize("content, message", [
    (b"\x00\x01 not a zip file at all" * 10, "is truncated or corrupt"),
    (None, "is truncated or corrupt"),  # the first half of a real checkpoint
])
def test_corrupt_and_truncated_files_name_the_path(finished_run, tmp_path, content, message):
    path = tmp_path / "bad.pt"
    path.write_bytes(content if content is not None else (finished_run / "best.pt").read_bytes()[:50_000])
    with pytest.raises(InputError, match=f"bad.pt' {message}"):
        load_checkpoint(path)


@pytest.mark.parametrize("state, found", [([1, 2, 3], "'list'"), ({"weights": torch.zeros(2)}, "None"),
                                          ({"format": 99}, "99")])
def test_other_kinds_of_file_name_the_format_found(tmp_path, state, found):
    path = tmp_path / "other.pt"
    torch.save(state, path)
    with pytest.raises(InputError, match=f"other.pt': format {found}, expected {CHECKPOINT_FORMAT}"):
        load_checkpoint(path)


def test_a_folder_is_not_said_to_be_missing(tmp_path, finished_run):
    with pytest.raises(InputError, match="is a folder, not a checkpoint file"):
        load_checkpoint(finished_run)
    with pytest.raises(FileNotFoundError, match="nowhere.pt': no such file"):
        load_checkpoint(tmp_path / "nowhere.pt")
    with pytest.raises(InputError, match="is a folder"):
        estimator.get("net-notoken", checkpoint=str(finished_run))


def test_the_commands_report_bad_checkpoints_in_one_line(capsys, finished_run, tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"garbage")
    fails(capsys, ["export-onnx", "--checkpoint", bad, "--out", tmp_path / "m.onnx"], "bad.pt",
          "truncated or corrupt")
    fails(capsys, ["model-info", "--checkpoint", finished_run], "is a folder")
    fails(capsys, ["train", "--data", tmp_path, "--out", tmp_path / "run", "--init", bad], "bad.pt")
    assert not (tmp_path / "m.onnx").exists() and not (tmp_path / "run").exists()


def test_shipped_checkpoints_and_a_runs_last_pt_still_load(finished_run):
    shipped = sorted((ROOT / "estimator" / "net" / "checkpoints").glob("*.pt"))
    assert shipped
    for path in shipped:
        assert load_checkpoint(path)["format"] == CHECKPOINT_FORMAT
    last = load_checkpoint(finished_run / "last.pt")
    assert {"optimizer", "scheduler", "rng", "model", "train_config"} <= set(last)
    assert isinstance(last["rng"]["shuffle"], torch.Tensor) and last["optimizer"]["state"]


def test_release_records_the_commands_of_every_stage_and_data_set(finished_run, tmp_path):
    import json

    from script_module import load_script

    release = load_script("release_checkpoint")
    dest = tmp_path / "shipped" / "net.pt"
    args = [str(finished_run), str(dest), "--command", "doublespot train --out B", "--previous-run", str(finished_run),
            "--previous-command", "doublespot train --out A", "--data-command", "doublespot dataset --out D2",
            "--previous-data-command", "doublespot dataset --out D1"]
    assert release.main(args) == 0
    info = json.loads((tmp_path / "shipped" / "net.json").read_text())
    assert info["train_command"] == "doublespot train --out B"
    assert info["previous_stage_commands"] == ["doublespot train --out A"]
    assert info["data_command"] == "doublespot dataset --out D2"
    assert info["previous_data_commands"] == ["doublespot dataset --out D1"]
    assert (tmp_path / "shipped" / "net.stage1.train_log.jsonl").is_file()
    assert "optimizer" not in load_checkpoint(dest)
    with pytest.raises(SystemExit) as stop:     # one --previous-command per --previous-run
        release.main(args[:4] + ["--previous-run", str(finished_run), "--previous-run", str(finished_run),
                                 "--previous-command", "x"])
    assert stop.value.code == 2
