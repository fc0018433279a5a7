"""Model-corrected centroids (atcog-mc, windowed-mc, gfit-mc): exactness on noiseless model spots, flags,
bad input, tables and cache, azimuth, uncertainty, and how the reports build them."""
from __future__ import annotations

import numpy as np
import pytest

import estimator
from estimator import Flag
from estimator.corrected import cache_info, clear_cache

MC = ["atcog-mc", "windowed-mc", "gfit-mc"]
FLUX, BACKGROUND = 2e4, 20.0


@pytest.fixture(scope="module")
def model():
    """The data set's spot model (96 pupil samples): the corrections use their own, with 64."""
    from simulator.optics import SpotModel

    return SpotModel(1.5, 0.4, window=32)


def noiseless(model, seidel, xy, azimuth=None):
    return FLUX * model(seidel, xy, azimuth) + BACKGROUND


@pytest.fixture(autouse=True)
def empty_cache():
    clear_cache()
    yield
    clear_cache()


def test_registered_with_the_estimator_interface():
    assert set(MC) <= set(estimator.names())
    est = estimator.get("gfit-mc", passes=3, tabulate="off", base_options={"shape": "circular"})
    assert est.passes == 3 and est.base_estimator.shape == "circular"
    with pytest.raises(ValueError, match="passes"):
        estimator.get("atcog-mc", passes=-1)
    with pytest.raises(ValueError, match="tabulate"):
        estimator.get("atcog-mc", tabulate="sometimes")
    with pytest.raises(ValueError, match="base_options.*k_sigma"):
        estimator.get("atcog-mc", base_options={"k_sigmaa": 2.0})
    with pytest.raises(ValueError, match="accepted options"):
        estimator.get("windowed-mc", pases=2)


@pytest.mark.parametrize("name", MC)
def test_priors_are_required(name, spots):
    with pytest.raises(ValueError, match="priors"):
        estimator.get(name)(spots([15.0, 16.0], [15.0, 16.0]))


@pytest.mark.parametrize("name", MC)
def test_noiseless_spots_at_the_prior_come_back_to_the_paraxial_point(name, model):
    # Bench-like aberrations (+-pi), the default two fixed-point passes; the base alone is off by ~1 px.
    rng = np.random.default_rng(3)
    seidel = rng.uniform(-np.pi, np.pi, (6, 5))
    truth = 15.5 + rng.uniform(-1.0, 1.0, (6, 2))
    windows = noiseless(model, seidel, truth)
    result = estimator.get(name).estimate(windows, seidel)
    assert not result.flags.any()
    np.testing.assert_allclose(result.xy, truth, rtol=0, atol=1e-3)
    assert np.abs(estimator.get(name.removesuffix("-mc"))(windows) - truth).max() > 0.3


@pytest.mark.parametrize("name", MC)
def test_strong_aberrations_converge_with_more_passes(name, model):
    # +-4 pi: a spot whose light reaches the window's edge has a bias that changes with its position, so two
    # fixed-point passes leave up to ~5e-3 px; three Broyden passes reach the fixed point.
    rng = np.random.default_rng(4)
    seidel = rng.uniform(-4 * np.pi, 4 * np.pi, (4, 5))
    truth = 15.5 + rng.uniform(-1.0, 1.0, (4, 2))
    result = estimator.get(name, passes=3, update="broyden").estimate(noiseless(model, seidel, truth), seidel)
    assert not result.flags.any()
    np.testing.assert_allclose(result.xy, truth, rtol=0, atol=1e-3)


def test_correction_history_and_estimated_signal(model):
    seidel = np.array([[0.5, 2.0, -1.0, 0.8, 1.5]])
    truth = np.array([[15.3, 16.2]])
    est = estimator.get("atcog-mc", passes=3)
    res = est.correct(noiseless(model, seidel, truth), seidel)
    steps = np.abs(res.xy_by_pass[:, 0] - truth[0]).max(axis=1)
    assert steps[0] > 0.5 and steps[1] < 1e-2 and steps[3] < 1e-4
    np.testing.assert_array_equal(res.xy_by_pass[-1], res.xy)
    np.testing.assert_allclose(res.signal_e, FLUX, rtol=2e-3)      # window sum over the model's energy
    np.testing.assert_allclose(res.background, BACKGROUND)
    assert res.corrected.all() and not res.tabulated.any()


@pytest.mark.parametrize("name", MC)
def test_bias_does_not_depend_on_the_signal_and_background_used(name, model):
    # The bases are invariant to S I + B on a noiseless window, so known or estimated S and B agree.
    seidel = np.array([[1.0, -2.5, 1.5, -0.5, 2.0], [-2.0, 1.0, 0.5, 2.0, -1.0]])
    truth = np.array([[15.2, 15.9], [16.1, 15.4]])
    windows = noiseless(model, seidel, truth)
    est = estimator.get(name)
    ref = est.correct(windows, seidel).xy
    for signal, bkg in ((1e3, 0.0), (1e6, 500.0)):
        np.testing.assert_allclose(est.correct(windows, seidel, signal_e=signal, background=bkg).xy, ref,
                                   rtol=0, atol=2e-6)


def test_flagged_base_windows_keep_flags_and_get_no_correction(spots):
    windows = np.concatenate([np.full((1, 32, 32), 7.5), spots(15.3, 16.1, background=5.0)])
    priors = np.array([[0.0, 3.0, 0.0, 0.0, 2.0]] * 2)
    base = estimator.get("atcog").estimate(windows)
    res = estimator.get("atcog-mc").correct(windows, priors)
    assert res.flags[0] == Flag.NO_SIGNAL and not res.corrected[0]
    np.testing.assert_array_equal(res.xy[0], base.xy[0])
    assert res.corrected[1] and abs(res.xy[1, 0] - base.xy[1, 0]) > 0.5


def test_a_correction_larger_than_allowed_is_a_fallback(spots):
    windows = spots([15.3, 15.3], [16.1, 16.1])
    priors = np.array([[0.0, 6.0, 0.0, 0.0, 4.0], [0.0, 0.0, 0.0, 0.0, 0.0]])
    est = estimator.get("atcog-mc", max_correction_px=0.5)
    result = est.estimate(windows, priors)
    assert result.flags[0] & Flag.FALLBACK and not result.flags[1]
    np.testing.assert_allclose(result.xy[0], estimator.get("atcog")(windows[:1])[0], rtol=0, atol=1e-12)


def test_a_model_window_lost_at_the_biased_estimate_is_retried_nearer_the_centre(model):
    # Strong coma and tilt move the spot ~6 px towards the edge; the model rendered at that estimate moves
    # another 6 px and the Gaussian fit loses it; the offset taken halfway to the centre rescues the pass.
    seidel = np.array([[-12.29, -9.29, -12.12, 6.08, -11.73]])
    truth = np.array([[10.69, 18.67]])
    windows = noiseless(model, seidel, truth)
    res = estimator.get("gfit-mc").correct(windows, seidel)
    assert res.base_xy[0, 0] < 5.0 and not res.flags.any() and res.corrected.all()
    np.testing.assert_allclose(res.xy, truth, rtol=0, atol=0.02)


def test_correct_flags_lets_chosen_base_flags_through(model):
    windows = np.full((1, 32, 32), 7.5)
    with pytest.raises(ValueError, match="correct_flags"):
        estimator.get("atcog-mc", correct_flags=int(Flag.NO_SIGNAL))
    est = estimator.get("windowed-mc", correct_flags=int(Flag.NOT_CONVERGED))
    assert est.correct(windows, np.zeros((1, 5))).flags[0] == Flag.NO_SIGNAL
    # One iteration of the windowed centroid leaves a comatic spot unconverged: corrected all the same.
    prior = np.array([[0.5, 3.0, 1.0, 0.5, 2.0]])
    window = noiseless(model, prior, np.array([[15.4, 15.8]]))
    plain = estimator.get("windowed-mc", base_options={"max_iter": 1}).correct(window, prior)
    let = estimator.get("windowed-mc", base_options={"max_iter": 1}, correct_flags=int(Flag.NOT_CONVERGED)).correct(
        window, prior)
    assert plain.flags[0] == Flag.NOT_CONVERGED and not plain.corrected[0]
    assert let.flags[0] == Flag.NOT_CONVERGED and let.corrected[0]


def test_tables_match_the_rendered_correction_and_are_shared(model):
    rng = np.random.default_rng(5)
    frames = 40
    seidel = np.repeat([[0.8, -2.0, 1.2, 0.5, -1.5]], frames, axis=0)
    truth = 15.5 + rng.uniform(-0.5, 0.5, (frames, 2))
    windows = rng.poisson(noiseless(model, seidel, truth)) + rng.normal(0.0, 5.0, (frames, 32, 32))
    rendered = estimator.get("gfit-mc", tabulate="off").correct(windows, seidel)
    tab = estimator.get("gfit-mc", tabulate="on")
    first = tab.correct(windows, seidel)
    assert first.tabulated.all() and cache_info()["misses"] >= 1
    np.testing.assert_allclose(first.xy, rendered.xy, rtol=0, atol=1e-5)
    built = cache_info()["misses"]
    # "auto": a prior with a table in the cache uses it, in another instance with the same optics too ...
    again = estimator.get("gfit-mc").correct(windows[:3], seidel[:3])
    assert again.tabulated.all() and cache_info()["misses"] == built
    np.testing.assert_array_equal(again.xy, first.xy[:3])
    # ... but not one with other optics, nor a prior seen for the first time and too rarely.
    assert not estimator.get("gfit-mc", w0_over_r=0.5).correct(windows[:3], seidel[:3]).tabulated.any()
    other = seidel[:3] * 1.01
    assert not estimator.get("gfit-mc").correct(windows[:3], other).tabulated.any()


@pytest.mark.parametrize("name", ["atcog-mc", "gfit-mc"])
def test_azimuth_pi_equals_the_window_frame_priors(name, model):
    seidel = np.array([[0.7, 2.2, -1.1, 0.4, 1.8]])
    truth = np.array([[15.6, 15.2]])
    windows = noiseless(model, seidel, truth, np.array([np.pi]))
    est = estimator.get(name)
    rotated = est.estimate(windows, seidel, azimuth_rad=np.pi)
    framed = est.estimate(windows, seidel * np.array([1, -1, 1, 1, -1]))
    np.testing.assert_allclose(rotated.xy, framed.xy, rtol=0, atol=1e-5)
    np.testing.assert_allclose(rotated.xy, truth, rtol=0, atol=1e-3)


@pytest.mark.parametrize("name", MC)
def test_sigma_covers_the_errors(name, model):
    # One prior, a sequence of noisy frames (tabulated: cheap); the per-axis errors fall within sigma_xy
    # about 68 % of the time (binomial sd for 240 axis errors: 3 %). atcog-mc's first-order sigma counts the
    # full noise of pixels near the threshold, whose clipped weights vary less: conservative, 0.75-0.8 here.
    rng = np.random.default_rng(6)
    frames = 120
    seidel = np.repeat([[0.5, 1.5, -0.8, 0.6, 1.0]], frames, axis=0)
    truth = 15.5 + rng.uniform(-0.5, 0.5, (frames, 2))
    windows = rng.poisson(3e3 * model(seidel, truth) + BACKGROUND) + rng.normal(0.0, 5.0, (frames, 32, 32))
    result = estimator.get(name, tabulate="on", table_phases=8).estimate(windows, seidel)
    covered = np.mean(np.abs(result.xy - truth) <= result.sigma_xy)
    assert 0.58 < covered < 0.86, covered


def test_model_sampling_beyond_tolerance_raises_naming_priors(spots):
    with pytest.raises(ValueError, match="priors"):
        estimator.get("atcog-mc").estimate(spots(15.0, 15.0), np.full((1, 5), 40.0))


def test_window_size_must_match_the_model(spots):
    with pytest.raises(ValueError, match="windows: size 24 x 24"):
        estimator.get("atcog-mc").estimate(spots(11.0, 11.0, size=24), np.zeros((1, 5)))


def test_reports_build_them_with_the_data_optics():
    from estimator.evaluate.runner import PRIOR_USERS, build_estimators
    from estimator.spacing.roster import Optics, build_roster, takes_azimuth

    roster = build_roster(Optics(pixels_per_lambda_f_over_d=2.0, read_noise_e=7.0), MC + ["mle"],
                          {"gfit-mc": {"passes": 1}})
    assert all(takes_azimuth(e) for e in roster.estimators.values())
    assert {n: e.pixels_per_lambda_f_over_d for n, e in roster.estimators.items()} == dict.fromkeys(MC + ["mle"], 2.0)
    assert roster.estimators["gfit-mc"].passes == 1 and roster.estimators["mle"].read_noise_e == 7.0
    config = {"pixels_per_lambda_f_over_d": 1.25, "w0_over_r": 0.45, "window": 32, "stop": False,
              "numerics": {"pupil_samples": 96}, "read_noise_e": 3.0}
    built, skipped = build_estimators(MC, config)
    assert not skipped and all(e.pixels_per_lambda_f_over_d == 1.25 and e.w0_over_r == 0.45 for e in built.values())
    assert set(MC) <= set(PRIOR_USERS)
