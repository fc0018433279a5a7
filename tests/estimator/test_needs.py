"""What each estimator declares it uses (``Estimator.needs``), and the runner and the spacing roster
building estimators from those declarations and a :class:`simulator.optics.ForwardModel`."""
from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import numpy as np
import pytest

import estimator
from estimator import base
from estimator.base import AZIMUTH, NEEDS, NOISE, OPTICS, PRIORS, Estimate, Estimator
from simulator.optics import ForwardModel, Numerics
from simulator.optics.forward import OPTICS_KEYS

#: Not a sample of names to test by: the declarations the shipped estimators are known to make.
EXPECTED = {
    "cog": set(), "tcog": set(), "atcog": set(), "iwcog": set(), "gfit": set(), "windowed": set(),
    "mle": {PRIORS, AZIMUTH, OPTICS, NOISE},
    "atcog-mc": {PRIORS, AZIMUTH, OPTICS}, "windowed-mc": {PRIORS, AZIMUTH, OPTICS}, "gfit-mc": {PRIORS, AZIMUTH, OPTICS},
    "net": {PRIORS, AZIMUTH}, "net-paper": {PRIORS, AZIMUTH}, "net-notoken": {PRIORS, AZIMUTH},
}

FM = ForwardModel(pixels_per_lambda_f_over_d=2.0, w0_over_r=0.5, window=24, numerics=Numerics(pupil_samples=80),
                  read_noise_e=7.0)


def _classes() -> dict[str, type[Estimator]]:
    estimator.names()
    return dict(base._REGISTRY)


def test_every_registered_estimator_declares_what_it_uses():
    for name, cls in _classes().items():
        declared = [k for k in cls.__mro__ if k is not Estimator and "needs" in vars(k)]
        assert declared, f"{name}: {cls.__qualname__} declares no needs"
        assert isinstance(cls.needs, frozenset) and cls.needs <= NEEDS, name
        assert estimator.needs_of(name) == cls.needs
        if name in EXPECTED:
            assert set(cls.needs) == EXPECTED[name], name


def test_declarations_agree_with_the_classes():
    """``AZIMUTH`` where the class takes the azimuth itself; ``OPTICS`` / ``NOISE`` where it has the keywords."""
    for name, cls in _classes().items():
        overrides = cls._estimate_local_at_azimuth is not Estimator._estimate_local_at_azimuth
        assert (AZIMUTH in cls.needs) == overrides, name
        fields = {f.name for f in dataclasses.fields(cls)} if dataclasses.is_dataclass(cls) else set()
        if OPTICS in cls.needs:
            assert {*OPTICS_KEYS, "numerics"} <= fields, name
        if NOISE in cls.needs:
            assert "read_noise_e" in fields, name


def test_register_refuses_an_unknown_declaration():
    with pytest.raises(ValueError, match="needs"):

        @estimator.register("test-bad-needs")
        class Bad(Estimator):
            needs: ClassVar[frozenset[str]] = frozenset({"psf"})

            def _estimate_local(self, windows, priors):
                raise AssertionError

    assert "test-bad-needs" not in estimator.names()


def test_forward_options_follow_the_declarations():
    assert type(estimator.get("cog")).forward_options(FM) == {}
    from estimator.corrected import CorrectedGaussianFit
    from estimator.mle import MaximumLikelihood

    assert MaximumLikelihood.forward_options(FM) == {**FM.optics(), "numerics": FM.numerics, "read_noise_e": 7.0}
    assert CorrectedGaussianFit.forward_options(FM.to_dict()) == {**FM.optics(), "numerics": FM.numerics}
    adc = dataclasses.replace(FM, adc=(2.0, 12, 100.0))
    assert MaximumLikelihood.forward_options(adc)["read_noise_e"] == pytest.approx(np.sqrt(49.0 + 4.0 / 12.0))
    with pytest.raises(NotImplementedError, match="read_noise_e_range"):
        MaximumLikelihood.forward_options(dataclasses.replace(FM, read_noise_e_range=(1.0, 4.0)))


def test_build_and_the_old_constructors_agree():
    from simulator.dataset import DatasetConfig

    mle = estimator.build("mle", FM, max_iter=5)
    assert (mle.pixels_per_lambda_f_over_d, mle.w0_over_r, mle.window, mle.read_noise_e, mle.max_iter) == \
        (2.0, 0.5, 24, 7.0, 5)
    assert mle.model.numerics.pupil_samples == 80
    assert type(mle).from_forward(FM, max_iter=5) == mle == type(mle).from_optics(FM, max_iter=5)
    config = DatasetConfig(n=10, **{k: getattr(FM, k) for k in (*OPTICS_KEYS, "numerics", "read_noise_e")}).to_dict()
    assert type(mle).from_dataset_config(config, max_iter=5) == mle
    mc = estimator.build("atcog-mc", config, passes=1)
    assert type(mc).from_dataset_config(config, passes=1) == mc == type(mc).from_optics(FM, passes=1)
    assert (mc.pixels_per_lambda_f_over_d, mc.window, mc.passes) == (2.0, 24, 1)
    # options replace what the forward model gives; no forward model: the estimator's own defaults
    assert estimator.build("mle", FM, read_noise_e=1.0).read_noise_e == 1.0
    assert estimator.build("mle") == estimator.get("mle")
    assert estimator.build("cog", FM) == estimator.get("cog")
    with pytest.raises(ValueError, match="no_such_option"):
        estimator.build("mle", FM, no_such_option=1)


@dataclasses.dataclass(frozen=True)
class _Modelling(Estimator):
    """Declares the optics, the noise and the priors; no name the runner or the roster could know."""

    needs: ClassVar[frozenset[str]] = frozenset({OPTICS, NOISE, PRIORS})

    pixels_per_lambda_f_over_d: float = 0.0
    w0_over_r: float = 0.0
    window: int = 0
    stop: bool = True
    numerics: Any = None
    read_noise_e: float = -1.0

    def _estimate_local(self, windows, priors):
        return Estimate(np.zeros((windows.shape[0], 2)), None, np.zeros(windows.shape[0], dtype=np.uint8))


@dataclasses.dataclass(frozen=True)
class _Rotating(_Modelling):
    needs: ClassVar[frozenset[str]] = frozenset({AZIMUTH})


@pytest.fixture
def fakes(monkeypatch):
    estimator.names()
    monkeypatch.setitem(base._REGISTRY, "test-modelling", _Modelling)
    monkeypatch.setitem(base._REGISTRY, "test-rotating", _Rotating)
    return ["test-modelling", "test-rotating"]


def test_the_roster_builds_from_the_declarations(fakes):
    from estimator.spacing.roster import Optics, build_roster, takes_azimuth

    roster = build_roster(Optics(pixels_per_lambda_f_over_d=2.0, read_noise_e=7.0), [*fakes, "cog"])
    modelling, rotating = roster.estimators["test-modelling"], roster.estimators["test-rotating"]
    assert (modelling.pixels_per_lambda_f_over_d, modelling.w0_over_r, modelling.window, modelling.read_noise_e) == \
        (2.0, 0.4, 32, 7.0)
    assert modelling.numerics == Numerics()
    assert rotating == _Rotating()  # declares neither optics nor noise: its own defaults
    assert [takes_azimuth(e) for e in (modelling, rotating, roster.estimators["cog"])] == [False, True, False]
    ranged = build_roster(Optics(read_noise_e_range=(1.0, 2.0)), fakes)
    assert list(ranged.estimators) == ["test-rotating"] and "read_noise_e_range" in ranged.skipped["test-modelling"]


def test_the_runner_builds_from_the_declarations(fakes):
    from estimator.evaluate import runner

    config = {**FM.to_dict(), "n": 10, "seed": 0}
    built, skipped = runner.build_estimators([*fakes, "cog"], config, {"test-rotating": {"window": 8}})
    assert not skipped
    modelling = built["test-modelling"]
    assert (modelling.pixels_per_lambda_f_over_d, modelling.window, modelling.numerics, modelling.read_noise_e) == \
        (2.0, 24, FM.numerics, 7.0)
    assert built["test-rotating"] == _Rotating(window=8)
    assert "test-modelling" in runner.prior_users() and "test-rotating" not in runner.prior_users()
    assert runner.PRIOR_USERS == runner.prior_users()
    built, skipped = runner.build_estimators(fakes, {**config, "read_noise_e_range": [1.0, 4.0]})
    assert list(built) == ["test-rotating"] and "read_noise_e_range" in skipped["test-modelling"]


def test_the_prior_sensitivity_runs_the_estimators_that_declare_priors(fakes):
    from estimator.evaluate import runner
    from estimator.evaluate.runner import EvaluationSettings

    rng = np.random.default_rng(0)
    n = 6
    data = {"windows": rng.uniform(0, 1, (n, 8, 8)), "truth_xy": np.zeros((n, 2)), "seidel": rng.normal(size=(n, 5)),
            "snr_db": np.linspace(5, 30, n)}
    ests = {"test-modelling": _Modelling(), "test-rotating": _Rotating(), "cog": estimator.get("cog")}
    out = runner._prior_sensitivity(ests, data, np.ones((n, 2)), EvaluationSettings(data_dir=".", sensitivity_n=n),
                                    lambda s, g, r: s, lambda line: None)
    assert list(out["estimators"]) == ["test-modelling"]
