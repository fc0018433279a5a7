"""``precision="bfloat16"`` of the networks: refused where it is not native, close to float32 where it is."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")

import estimator  # noqa: E402
from estimator.net import predict  # noqa: E402
from estimator.net.estimator import CHECKPOINT_DIR  # noqa: E402

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"


def _fixture(name: str) -> dict:
    pins = json.loads((FIXTURES / "pinned-accuracy.json").read_text())
    with np.load(FIXTURES / pins["fixtures"][pins["estimators"][name]["fixture"]]) as f:
        return {k: f[k] for k in f.files}


def test_unknown_precision_is_refused_naming_the_choices():
    with pytest.raises(ValueError, match="precision = 'float16': must be one of float32, bfloat16"):
        estimator.get("net", precision="float16")


def test_bfloat16_is_refused_without_native_support(monkeypatch):
    monkeypatch.setattr(predict, "native_bfloat16", lambda device: False)
    with pytest.raises(ValueError, match="no native bfloat16.*use 'float32'"):
        estimator.get("net", precision="bfloat16")


@pytest.mark.skipif(not predict.native_bfloat16(predict.torch.device("cpu")), reason="no native bfloat16 on this CPU")
@pytest.mark.parametrize("name", ["net", "net-paper"])
def test_bfloat16_positions_stay_close_to_float32(name):
    data = _fixture(name)
    path = CHECKPOINT_DIR / f"{name}.pt"
    runs = {p: estimator.get(name, checkpoint=path, precision=p).estimate(
        data["windows"], data["seidel"], azimuth_rad=data.get("azimuth_rad")) for p in ("float32", "bfloat16")}
    a, b = runs["float32"], runs["bfloat16"]
    assert not np.array_equal(a.xy, b.xy)                       # it did run in another arithmetic
    assert np.abs(a.xy - b.xy).max() < 0.25                     # px: 8 significant bits of a few-px offset
    rmse = {p: float(np.sqrt(np.mean(((r.xy - data["truth_xy"]) ** 2).sum(axis=1)))) for p, r in runs.items()}
    assert abs(rmse["bfloat16"] / rmse["float32"] - 1) < 0.02
    np.testing.assert_array_equal(a.flags, b.flags)
    if a.sigma_xy is not None:
        assert np.all(np.abs(np.log(b.sigma_xy / a.sigma_xy)) < 0.1)
