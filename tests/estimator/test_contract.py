"""The estimator interface contract, run against every registered estimator, and the registry itself."""
from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

import estimator
from estimator import Estimate, Flag, base

EXPECTED = {"cog", "tcog", "atcog", "iwcog", "gfit", "windowed", "mle", "net", "net-paper", "net-notoken",
            "atcog-mc", "windowed-mc", "gfit-mc"}
NAMES = sorted(set(estimator.names()) | EXPECTED)

# Noiseless, well-contained pixel-integrated Gaussian (sigma 1.6 px, >= 9 sigma from every edge).
# cog / atcog: the first moment of a pixel-integrated symmetric profile equals its centre up to the
#   aliasing term ~exp(-2 pi^2 sigma^2) ~ 1e-22 and the truncated tail mass ~1e-19: 1e-9 is float64 room.
# iwcog: the weights I^2 alias like a Gaussian of sigma / sqrt(2): exp(-pi^2 sigma^2) ~ 1e-11.
# windowed: the iteration stops on a step below 2e-4 px, so its error is bounded by that rule.
# gfit: the model is exact; the fit stops on a centre step below 1e-7 px.
# tcog: clipping at 10 % of the peak is not symmetric on the pixel grid at a sub-pixel offset (measured
#   up to 8.2e-3 px over a grid of offsets).
# *-mc: the base's error plus the offset of the symmetric model spot at the zero prior, zero up to the float32
#   rounding of the model (measured below 1e-6 px); windowed-mc keeps the windowed step rule's 2e-4 px.
NOISELESS_TOL_PX = {"cog": 1e-9, "atcog": 1e-9, "iwcog": 1e-8, "windowed": 2e-4, "gfit": 1e-6, "tcog": 0.015,
                    "atcog-mc": 1e-5, "windowed-mc": 4e-4, "gfit-mc": 1e-5}
DEFAULT_NOISELESS_TOL_PX = 0.05
# The network runs in float32: torch's CPU kernels block a batch of one differently from a batch of
# many, which changes the rounding of a bias of a few px by ~1e-7 px (float32 eps times the bias scale
# and the accumulation depth); 1e-5 px bounds that with a margin. The MLE evaluates the spot model in
# float32 (Numerics.dtype) through BLAS products over the batch (its default forward model,
# estimator.forward.GridForward). On an AVX2 CPU without AVX-512, BLAS rounds one spot's rows
# differently when they sit in the product of a batch of six (up to 3e-8 in the model's intensities,
# normalised to unit energy; measured), and the fitted positions below differ by up to 1.4e-7 px (none
# on an AVX-512 CPU); a fit that then stops one step earlier or later differs by less
# than its step tolerance, xtol_px (1e-5 px, batch_tolerance). Everything else is float64: 1e-12.
BATCH_TOL_PX = {"net": 1e-5, "net-paper": 1e-5, "net-notoken": 1e-5}


def batch_tolerance(name: str, est: estimator.Estimator) -> float:
    """How far a batch of one may lie from the same spot in a batch of many (notes above)."""
    if name in BATCH_TOL_PX:
        return BATCH_TOL_PX[name]
    return float(getattr(est, "xtol_px", 1e-12)) if name == "mle" else 1e-12


def noiseless_tolerance(name: str, est: estimator.Estimator) -> float:
    """The bound on the error for a noiseless symmetric spot.

    A learned estimator's accuracy is statistical: it is measured per SNR bin against the bound in
    ``docs/benchmarks/accuracy-vs-time.md``. Here the contract asks that it recovers a clean symmetric
    spot (a Gaussian, not the spot model's own shape) within twice its validation RMSE, recorded in its
    checkpoint: a broken or mis-wired network (wrong sign of eq. 6, swapped axes, lost normalisation) is
    off by pixels and fails.
    """
    predictor = getattr(est, "predictor", None)
    if predictor is not None and getattr(predictor, "best_val_rmse_px", None):
        return max(DEFAULT_NOISELESS_TOL_PX, 2.0 * predictor.best_val_rmse_px)
    return NOISELESS_TOL_PX.get(name, DEFAULT_NOISELESS_TOL_PX)


def make(name: str) -> estimator.Estimator:
    """The estimator ``name``; one that is expected but not registered, or that cannot be built (a learned
    estimator whose shipped checkpoint is missing), fails the test: it is a broken estimator, not one to skip."""
    if name not in estimator.names():
        pytest.fail(f"estimator {name!r} is not registered (registered: {', '.join(estimator.names())})")
    try:
        return estimator.get(name)
    except FileNotFoundError as err:
        pytest.fail(f"estimator {name!r} cannot be built: a file it needs is missing: {err}")


def noisy_batch(spots, rng: np.random.Generator, n: int) -> np.ndarray:
    x0 = rng.uniform(13.0, 18.0, n)
    y0 = rng.uniform(13.0, 18.0, n)
    clean = spots(x0, y0, flux=rng.uniform(2e3, 2e4, n), background=10.0)
    return rng.poisson(clean) + rng.normal(0.0, 3.0, clean.shape)


@pytest.mark.parametrize("name", NAMES)
class TestEstimatorContract:
    def test_noiseless_symmetric_spot_recovered(self, name, spots):
        est = make(name)
        truth = np.array([[15.37, 16.21], [16.5, 15.5], [15.0, 16.83], [15.91, 15.08]])
        result = est.estimate(spots(truth[:, 0], truth[:, 1]), priors=np.zeros((4, 5)))
        assert isinstance(result, Estimate)
        assert result.xy.dtype == np.float64 and result.flags.dtype == np.uint8
        tol = noiseless_tolerance(name, est)
        np.testing.assert_allclose(result.xy, truth, rtol=0, atol=tol)
        # A Gaussian is not the spot model's shape: a model-based fit (mle) says so with MISFIT; a noiseless
        # window lies outside any noisy training range, which a learned estimator says with OUT_OF_RANGE.
        # Nothing else may be raised.
        assert not (result.flags & ~np.uint8(Flag.MISFIT | Flag.OUT_OF_RANGE)).any()
        np.testing.assert_array_equal(est(spots(truth[:, 0], truth[:, 1]), priors=np.zeros((4, 5))), result.xy)

    def test_batch_of_one_equals_batch_of_many(self, name, spots):
        est = make(name)
        windows = noisy_batch(spots, np.random.default_rng(11), 6)
        priors = np.zeros((6, 5))
        many = est.estimate(windows, priors)
        for k in range(6):
            one = est.estimate(windows[k : k + 1], priors[k : k + 1])
            np.testing.assert_allclose(one.xy[0], many.xy[k], rtol=0, atol=batch_tolerance(name, est))
            assert one.flags[0] == many.flags[k]

    def test_origin_translation_translates_answer(self, name, spots):
        est = make(name)
        rng = np.random.default_rng(12)
        windows = noisy_batch(spots, rng, 5)
        origins = np.column_stack([rng.integers(0, 2016, 5), rng.uniform(0, 2016, 5)])
        local = est(windows, np.zeros((5, 5)))
        np.testing.assert_allclose(est(windows, np.zeros((5, 5)), origins), local + origins, rtol=0, atol=1e-12)

    def test_frame_corner_window_matches_local_coordinates(self, name, spots):
        est = make(name)
        window = spots(30.2, 29.7, sigma=1.2)
        origin = np.array([[2016.0, 2016.0]])
        framed = est(window, np.zeros((1, 5)), origin)
        np.testing.assert_allclose(framed - origin, est(window, np.zeros((1, 5))), rtol=0, atol=1e-9)

    @pytest.mark.parametrize(
        "case", ["zeros", "constant", "negative", "hot_pixel", "photons_1e9", "zero_mean_noise", "int_counts"]
    )
    def test_finite_output_for_finite_input(self, name, spots, case):
        est = make(name)
        rng = np.random.default_rng(13)
        shape = (3, 32, 32)
        windows = {
            "zeros": lambda: np.zeros(shape),
            "constant": lambda: np.full(shape, 7.5),
            "negative": lambda: spots([15.2] * 3, [16.1] * 3) - 80.0 + rng.normal(0, 2.0, shape),
            "hot_pixel": lambda: np.pad(np.full((3, 1, 1), 1e6), ((0, 0), (5, 26), (9, 22))),
            "photons_1e9": lambda: spots([15.2, 3.0, 28.4], [16.1, 27.5, 2.2], flux=1e9),
            "zero_mean_noise": lambda: rng.normal(0.0, 1.0, shape),
            "int_counts": lambda: rng.poisson(spots([15.2] * 3, [16.1] * 3, background=2.0)).astype(np.int32),
        }[case]()
        result = est.estimate(windows, np.zeros((3, 5)))
        assert result.xy.shape == (3, 2) and np.isfinite(result.xy).all()
        if result.sigma_xy is not None:
            assert not np.isnan(result.sigma_xy).any()
        if case == "hot_pixel":
            # Within half a pixel of the hot pixel; a learned estimator's extrapolation (a single 1e6 e- pixel
            # lies outside its training range) may miss by more, within 2 px, only when it says so.
            err = np.abs(result.xy - [[9.0, 5.0]]).max(axis=1)
            extrapolated = (result.flags & np.uint8(Flag.OUT_OF_RANGE)) != 0
            assert np.all((err <= 0.5) | (extrapolated & (err <= 2.0))), (result.xy, result.flags)

    def test_float32_and_float64_windows_agree(self, name, spots):
        est = make(name)
        windows = noisy_batch(spots, np.random.default_rng(14), 4).astype(np.float32)
        priors = np.zeros((4, 5))
        np.testing.assert_allclose(est(windows, priors), est(windows.astype(np.float64), priors), rtol=0, atol=1e-12)

    def test_empty_batch_gives_empty_positions(self, name):
        est = make(name)
        result = est.estimate(np.zeros((0, 32, 32)), np.zeros((0, 5)))
        assert result.xy.shape == (0, 2) and result.flags.shape == (0,)


def test_names_cover_the_classic_family():
    assert {"cog", "tcog", "atcog", "iwcog", "gfit", "windowed"} <= set(estimator.names())


def test_get_unknown_name_lists_known_names():
    with pytest.raises(ValueError, match="unknown estimator 'nope'.*cog"):
        estimator.get("nope")


def test_get_rejects_unknown_option_naming_accepted_ones():
    with pytest.raises(ValueError, match="accepted options.*fraction"):
        estimator.get("tcog", fractoin=0.2)


def test_get_passes_options_to_the_estimator():
    assert estimator.get("tcog", fraction=0.25).fraction == 0.25
    with pytest.raises(ValueError, match="fraction"):
        estimator.get("tcog", fraction=1.5)


def test_register_refuses_a_taken_name():
    with pytest.raises(ValueError, match="already taken"):

        @estimator.register("cog")
        class Other(estimator.Estimator):
            def _estimate_local(self, windows, priors):
                raise AssertionError

    assert estimator.get("cog").__class__.__name__ == "CenterOfGravity"


def test_import_is_light():
    code = "import sys, estimator; print(sorted(m for m in ('torch', 'drjit', 'mitsuba', 'scipy') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_discovery_skips_missing_provider_but_not_missing_dependency(tmp_path, monkeypatch):
    package = tmp_path / "fake_providers"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "broken.py").write_text(textwrap.dedent("import a_dependency_that_does_not_exist\n"))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(base, "_discovered", False)
    monkeypatch.setattr(base, "PROVIDER_MODULES", ("estimator.classic", "fake_providers.absent"))
    assert "cog" in estimator.names()
    monkeypatch.setattr(base, "_discovered", False)
    monkeypatch.setattr(base, "PROVIDER_MODULES", ("estimator.classic", "fake_providers.broken"))
    with pytest.raises(ModuleNotFoundError, match="a_dependency_that_does_not_exist"):
        estimator.names()


def test_flags_count_counts_bits():
    flags = np.array([0, Flag.FALLBACK, Flag.FALLBACK | Flag.NOT_CONVERGED, Flag.NO_SIGNAL], dtype=np.uint8)
    result = Estimate(np.zeros((4, 2)), None, flags)
    assert result.count(Flag.FALLBACK) == 2
    assert result.count(Flag.FALLBACK | Flag.NOT_CONVERGED) == 1
