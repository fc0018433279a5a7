"""Numerics of the spot model: independent implementations, gradients, batching, caching, precision and
bad input.  Tolerances are stated next to each check with the reason they follow from the numerics."""
from __future__ import annotations

import math

import numpy as np
import pytest
from psf_helpers import cog, peak_relative_error

from simulator.optics import Numerics, SamplingError, SpotModel
from simulator.optics.reference import fft_intensity, mft_windows

F64 = dict(dtype="float64")
RNG_SEED = 7_2024




# ---------------------------------------------------------------------------------------------
# Cross-implementation
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("stop", [True, False])
def test_mft_equals_zero_padded_fft_on_a_commensurate_grid(stop):
    # p = 2, N = 64 padded to M = 128: FFT bins are 2 p / (M step) = 1 px when step = 1/32, i.e. a grid
    # extent of 1 R.  With the stop that is the unit disc; without it the extent a sqrt(ln(1/t)) is 1
    # for t = exp(-1 / a^2).  The model then samples (q = 1 midpoint) at pixel centres that are FFT
    # bins, and |FFT|^2 equals |MFT|^2 term by term (the half-sample offset of the grid and the
    # fftshift are phases that |.|^2 drops).  The FFT's pupil uses the polar-form phase, the model the
    # Cartesian basis.  Both are float64 sums of N^2 = 4096 unit-size terms: round-off ~1e-14 of the
    # peak; tolerance 1e-12.
    p, n, m = 2.0, 64, 128
    a = 2.0 if stop else 0.3
    tail = 1e-6 if stop else math.exp(-1.0 / a ** 2)
    model = SpotModel(p, a, window=32, stop=stop,
                      numerics=Numerics(pupil_samples=n, subpixel=1, subpixel_rule="midpoint",
                                        tail_amplitude=tail, **F64))
    assert model.grid.step * m / (2 * p) == pytest.approx(1.0, abs=1e-14)
    seidel = np.array([0.8, -1.1, 0.9, -0.7, 1.5])
    azimuth = 0.6
    centre = (16, 15)
    image = model(seidel[None], np.array([centre], float), azimuth_rad=[azimuth])[0]
    intensity, x = fft_intensity(model.grid, p, seidel, m, azimuth=azimuth)
    k0 = m // 2
    cut = intensity[k0 - centre[1]:k0 - centre[1] + 32, k0 - centre[0]:k0 - centre[0] + 32]
    np.testing.assert_allclose(x[k0 - centre[0]:k0 - centre[0] + 32], np.arange(32) - centre[0], atol=1e-12)
    assert peak_relative_error(image, cut) < 1e-12


@pytest.mark.parametrize("stop", [False, True])
def test_drjit_model_equals_numpy_mft_with_polar_phase(stop):
    # Same algorithm, independent code: complex128 numpy with the Seidel phase in polar form (rho, t).
    # Any grid, Gauss-Legendre nodes, random sub-pixel centres and azimuths; float64 round-off
    # ~1e-14 of the peak; tolerance 1e-12.
    rng = np.random.default_rng(RNG_SEED)
    b = 3
    a = 2.0 if stop else 0.4
    model = SpotModel(1.5, a, window=32, stop=stop, numerics=Numerics(pupil_samples=96, subpixel=3, **F64))
    seidel = rng.uniform(-3.0, 3.0, (b, 5))
    centres = 15.5 + rng.uniform(-4.0, 4.0, (b, 2))
    azimuth = rng.uniform(-math.pi, math.pi, b)
    image = model(seidel, centres, azimuth_rad=azimuth)
    reference = mft_windows(model.grid, model.p, seidel, centres, 32, 3, azimuth=azimuth)
    assert peak_relative_error(image, reference) < 1e-12


# ---------------------------------------------------------------------------------------------
# Gradients
# ---------------------------------------------------------------------------------------------
def test_jacobian_matches_central_differences():
    # Central differences with step h have truncation error h^2/6 |f'''| and round-off
    # eps |f| / h.  The intensity varies on scales of ~1 px and ~1 rad, so with h = 1e-4 the
    # truncation is ~1e-9 relative and the round-off 1e-16 / 1e-4 ~ 1e-12 of the peak.  Relative error
    # max|J - FD| / max|J| per parameter < 1e-6 leaves a wide margin and would catch any wrong factor,
    # sign or missing chain-rule term (those are O(1)).
    rng = np.random.default_rng(RNG_SEED + 1)
    b = 2
    model = SpotModel(1.5, 0.4, window=32, numerics=Numerics(pupil_samples=64, subpixel=2, **F64))
    seidel = rng.uniform(-2.0, 2.0, (b, 5))
    centres = 15.5 + rng.uniform(-2.0, 2.0, (b, 2))
    azimuth = rng.uniform(-math.pi, math.pi, b)
    wrt = ("x", "y", "S1", "S2", "S3", "S4", "S5")
    jac = model.jacobian(seidel, centres, azimuth_rad=azimuth, wrt=wrt)
    h = 1e-4
    for k, name in enumerate(wrt):
        ds, dc = np.zeros_like(seidel), np.zeros_like(centres)
        if name in ("x", "y"):
            dc[:, "xy".index(name)] = h
        else:
            ds[:, int(name[1]) - 1] = h
        fd = (model(seidel + ds, centres + dc, azimuth) - model(seidel - ds, centres - dc, azimuth)) / (2 * h)
        err = np.abs(jac[:, k] - fd).max() / np.abs(jac[:, k]).max()
        assert err < 1e-6, (name, err)


def test_jacobian_wrt_centre_moves_the_centroid_one_to_one():
    # Default ``wrt`` is (x, y): moving the paraxial point by dx moves the image, so the x-derivative
    # summed with pixel coordinates is d CoG_x / dx = 1 for a contained spot (CoG = centre + const),
    # and d CoG_y / dx = 0.  The CoG pixelation bias of this spot is ~1e-13 px (p = 2, w0/R = 0.5), so
    # the tolerance is 1e-9.
    model = SpotModel(2.0, 0.5, window=32, numerics=Numerics(pupil_samples=64, subpixel=4, **F64))
    seidel = np.array([[0.0, 1.5, 0.0, 0.5, 0.0]])
    centres = np.array([[15.2, 16.1]])
    jac = model.jacobian(seidel, centres)
    assert jac.shape == (1, 2, 32, 32)
    rows, cols = np.mgrid[0:32, 0:32]
    # The window holds all the energy, so d(sum I)/dx = 0 and dCoG/dx = sum(x dI/dx).
    np.testing.assert_allclose([(jac[0, 0] * cols).sum(), (jac[0, 0] * rows).sum(), jac[0, 0].sum()],
                               [1.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose([(jac[0, 1] * cols).sum(), (jac[0, 1] * rows).sum(), jac[0, 1].sum()],
                               [0.0, 1.0, 0.0], atol=1e-9)


# ---------------------------------------------------------------------------------------------
# Batching, chunking, determinism, kernel cache
# ---------------------------------------------------------------------------------------------
def _batch_inputs(b: int, seed: int):
    rng = np.random.default_rng(seed)
    return (rng.uniform(-4 * math.pi, 4 * math.pi, (b, 5)), 15.5 + rng.uniform(-5.0, 5.0, (b, 2)),
            rng.uniform(-math.pi, math.pi, b))


def test_batch_equals_loop_of_single_spots_float64():
    # Each spot's arithmetic is the same in a batch and alone (the batched matmul only adds a batch
    # index); float64 summation order may differ inside the GEMM, ~1e-16 per term; tolerance 1e-13 of
    # the peak.
    model = SpotModel(1.5, 0.4, window=32, numerics=Numerics(**F64))
    seidel, centres, azimuth = _batch_inputs(5, RNG_SEED + 2)
    batch = model(seidel, centres, azimuth)
    loop = np.concatenate([model(seidel[i:i + 1], centres[i:i + 1], azimuth[i:i + 1]) for i in range(5)])
    assert peak_relative_error(batch, loop) < 1e-13


def test_batch_equals_loop_of_single_spots_float32():
    # float32: the same kernels per spot; if the GEMM blocking changed with the batch size the
    # difference would be float32 round-off of N-term sums, ~1e-6 of the peak, the bound checked.
    model = SpotModel(1.5, 0.4, window=32)
    seidel, centres, azimuth = _batch_inputs(5, RNG_SEED + 3)
    batch = model(seidel, centres, azimuth)
    loop = np.concatenate([model(seidel[i:i + 1], centres[i:i + 1], azimuth[i:i + 1]) for i in range(5)])
    assert peak_relative_error(batch, loop) < 1e-6


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_chunked_batches_equal_one_launch(dtype):
    # batch_size = 3 splits 7 spots into launches of 3, 3 and 1; as above, 1e-13 (float64) or 1e-6
    # (float32) of the peak.
    seidel, centres, azimuth = _batch_inputs(7, RNG_SEED + 4)
    big = SpotModel(1.5, 0.4, numerics=Numerics(dtype=dtype))(seidel, centres, azimuth)
    small = SpotModel(1.5, 0.4, numerics=Numerics(dtype=dtype, batch_size=3))(seidel, centres, azimuth)
    assert peak_relative_error(small, big) < (1e-13 if dtype == "float64" else 1e-6)


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_same_inputs_give_same_bytes(dtype):
    model = SpotModel(1.5, 0.4, numerics=Numerics(dtype=dtype))
    seidel, centres, azimuth = _batch_inputs(4, RNG_SEED + 5)
    first = model(seidel, centres, azimuth).tobytes()
    assert model(seidel.copy(), centres.copy(), azimuth.copy()).tobytes() == first
    again = SpotModel(1.5, 0.4, numerics=Numerics(dtype=dtype))(seidel, centres, azimuth)
    assert again.tobytes() == first


@pytest.mark.parametrize("q", [2, 3])
@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_pixel_integral_is_the_node_weight_product(q, dtype):
    # The pixel integral sums each pixel's q x q node samples with the rule's weights: the banded product
    # Bq S Bq^T, here in float64 numpy (float64 model: ~1e-16 relative round-off; float32: ~1e-7).  At
    # q = 2 the Gauss-Legendre weights are 1/2, so every product is exact and each pixel is one rounding
    # of the same two sums in any order: the float32 pixels equal numpy's float32 sums bit for bit.
    from simulator.optics.pupil import subpixel_nodes

    model = SpotModel(1.5, 0.4, numerics=Numerics(subpixel=q, dtype=dtype))
    w = model.window
    np_dtype = np.float64 if dtype == "float64" else np.float32
    samples = np.random.default_rng(RNG_SEED + 6).uniform(0.0, 1.0, (3, w * q, w * q)).astype(np_dtype)
    got = np.asarray(model._bin(model._to_dr(samples)), dtype=np.float64)
    _, weights = subpixel_nodes(q, "gauss-legendre")
    bq = np.zeros((w, w * q))
    for j in range(w):
        bq[j, j * q:(j + 1) * q] = weights
    want = bq @ samples.astype(np.float64) @ bq.T
    assert np.max(np.abs(got - want)) < (1e-14 if dtype == "float64" else 1e-6) * want.max()
    if q == 2 and dtype == "float32":
        rows = np.float32(0.5) * samples[:, 0::2, :] + np.float32(0.5) * samples[:, 1::2, :]
        exact = np.float32(0.5) * rows[:, :, 0::2] + np.float32(0.5) * rows[:, :, 1::2]
        assert got.astype(np.float32).tobytes() == exact.tobytes()


def _compiled_kernels(dr, fn) -> int:
    dr.kernel_history_clear()
    with dr.scoped_set_flag(dr.JitFlag.KernelHistory, True):
        fn()
        history = dr.kernel_history()
    return sum(1 for k in history if k["type"] == dr.KernelType.JIT and not k.get("cache_hit", True))


def test_second_call_with_new_values_does_not_recompile():
    # Python scalars baked into kernels or freshly wrapped numpy memory would make every call compile
    # anew (0.4 to 0.8 s each); a second call of the same batch size with new values must hit the
    # kernel cache for the image and for the Jacobian.
    from simulator.backend import drjit_llvm

    drjit_llvm()
    import drjit as dr

    model = SpotModel(1.5, 0.4, numerics=Numerics(pupil_samples=64))
    s1, c1, a1 = _batch_inputs(3, RNG_SEED + 6)
    s2, c2, a2 = _batch_inputs(3, RNG_SEED + 7)
    model(s1, c1, a1)
    assert _compiled_kernels(dr, lambda: model(s2, c2, a2)) == 0
    model.jacobian(s1, c1, a1, wrt=("x", "S2"))
    assert _compiled_kernels(dr, lambda: model.jacobian(s2, c2, a2, wrt=("x", "S2"))) == 0


def test_kernel_history_sees_a_fresh_compilation():
    # Guards the test above against a history that never reports a cache miss: a Python float is baked
    # into the kernel as a literal, so a value never used before needs a fresh compilation.
    import time

    from simulator.backend import drjit_llvm

    llvm = drjit_llvm()
    import drjit as dr

    literal = 1.0 + (time.perf_counter_ns() % 1_000_003) / 7.0
    assert _compiled_kernels(dr, lambda: dr.eval(dr.arange(llvm.Float64, 16) * literal)) == 1


# ---------------------------------------------------------------------------------------------
# Precision
# ---------------------------------------------------------------------------------------------
def test_float32_centroid_agrees_with_float64():
    # The data set's sampling (p = 1.5, w0/R = 0.4) at the default numerics, Seidel vectors over the
    # paper's range.  float32 rounding of phases up to ~1e2 rad (~1e-5 rad) and of N-term sums moves the
    # CoG by ~1e-6 px (measured 1e-6); the contract is 1e-4 px.
    rng = np.random.default_rng(RNG_SEED + 9)
    b = 24
    seidel = rng.uniform(-4 * math.pi, 4 * math.pi, (b, 5))
    centres = 15.5 + rng.uniform(-5.0, 5.0, (b, 2))
    azimuth = rng.uniform(-math.pi, math.pi, b)
    single = SpotModel(1.5, 0.4)(seidel, centres, azimuth)
    double = SpotModel(1.5, 0.4, numerics=Numerics(dtype="float64"))(seidel, centres, azimuth)
    assert Numerics().dtype == "float32"
    assert np.abs(cog(single) - cog(double)).max() < 1e-4
    assert peak_relative_error(single, double) < 1e-5


def test_default_numerics_meet_the_centroid_contract():
    # The contract: centroid error <= 1e-4 px for |S_i| <= 4 pi at the default numerics (float32,
    # N = 96, q = 2 Gauss-Legendre), against a converged float64 reference (N = 128, q = 4, which agrees
    # with N = 192, q = 6 to 2e-9 px and 2e-8 of the peak).  Measured 7e-6 px.  The pixel values at the
    # default are good to ~5e-4 of the peak (two nodes per pixel on a spot of w = 2.4 px), bound 1e-3.
    rng = np.random.default_rng(RNG_SEED + 10)
    b = 12
    seidel = rng.uniform(-4 * math.pi, 4 * math.pi, (b, 5))
    centres = 15.5 + rng.uniform(-5.0, 5.0, (b, 2))
    azimuth = rng.uniform(-math.pi, math.pi, b)
    default = SpotModel(1.5, 0.4)(seidel, centres, azimuth)
    reference = SpotModel(1.5, 0.4, numerics=Numerics(pupil_samples=128, subpixel=4, **F64))(
        seidel, centres, azimuth)
    assert np.abs(cog(default) - cog(reference)).max() < 1e-4
    per_spot = np.abs(default - reference).max(axis=(1, 2)) / reference.max(axis=(1, 2))
    assert per_spot.max() < 1e-3


# ---------------------------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def small_model() -> SpotModel:
    return SpotModel(1.5, 0.4, numerics=Numerics(pupil_samples=64))


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_seidel_or_centres_are_rejected(small_model, bad):
    seidel = np.zeros((2, 5))
    centres = np.full((2, 2), 15.5)
    seidel_bad = seidel.copy()
    seidel_bad[1, 2] = bad
    centres_bad = centres.copy()
    centres_bad[0, 1] = bad
    with pytest.raises(ValueError, match="seidel"):
        small_model(seidel_bad, centres)
    with pytest.raises(ValueError, match="centres"):
        small_model(seidel, centres_bad)
    with pytest.raises(ValueError, match="seidel"):
        small_model.jacobian(seidel_bad, centres)
    with pytest.raises(ValueError, match="azimuth_rad"):
        small_model(seidel, centres, azimuth_rad=[0.0, bad])


def test_wrong_shapes_are_rejected(small_model):
    with pytest.raises(ValueError, match="seidel"):
        small_model(np.zeros((2, 4)), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="batch size"):
        small_model(np.zeros((2, 5)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="wrt"):
        small_model.jacobian(np.zeros((1, 5)), np.full((1, 2), 15.5), wrt=("z",))


@pytest.mark.parametrize("window", [3, 0, -5, 4.0, True, 513])
def test_window_out_of_range_is_rejected(window):
    with pytest.raises(ValueError, match=r"window must be an integer in \[4, 512\]"):
        SpotModel(1.5, 0.4, window=window)


@pytest.mark.parametrize("field, value", [
    ("pupil_samples", 7), ("pupil_samples", 1025), ("pupil_samples", 64.0),
    ("subpixel", 0), ("subpixel", 17), ("batch_size", 0),
    ("subpixel_rule", "simpson"), ("dtype", "float16"),
    ("tail_amplitude", 0.0), ("tail_amplitude", 0.5), ("alias_tolerance", 0.0),
])
def test_numerics_out_of_range_is_rejected(field, value):
    with pytest.raises(ValueError, match=field):
        Numerics(**{field: value})


@pytest.mark.parametrize("field, value", [
    ("pixels_per_lambda_f_over_d", 0.0), ("pixels_per_lambda_f_over_d", -1.0),
    ("pixels_per_lambda_f_over_d", 101.0), ("pixels_per_lambda_f_over_d", math.nan),
    ("w0_over_r", 0.0), ("w0_over_r", 0.01), ("w0_over_r", 1e3), ("w0_over_r", math.inf),
])
def test_optics_out_of_range_is_rejected(field, value):
    kwargs = {"pixels_per_lambda_f_over_d": 1.5, "w0_over_r": 0.4, field: value}
    with pytest.raises(ValueError, match=field):
        SpotModel(**kwargs)


def test_window_beyond_alias_free_field_raises_sampling_error():
    # N = 32 without a stop: grid step 2 * 0.4 * sqrt(ln 1e6) / 32 = 0.093 R, so the image repeats every
    # 2 p / step = 32.3 px, less than window + 4 p = 70 px.
    with pytest.raises(SamplingError, match=r"window of 64 px.*N=32.*repeats the image every 32\.\d px"):
        SpotModel(1.5, 0.4, window=64, numerics=Numerics(pupil_samples=32))
    assert issubclass(SamplingError, ValueError)


def test_unresolved_aberrations_raise_sampling_error_naming_the_numbers():
    # N = 32 without a stop (p = 1.5, w0/R = 0.3): grid step 2 * 0.3 * sqrt(ln 1e6) / 32 = 0.07 R, so
    # the image repeats every 2 p / step = 43 px, enough for the 32 px window itself (needs 38 px).
    # |S| = 4 pi throws light up to (p / pi) |grad Phi| ~ 1e2 px from the paraxial point, far beyond the
    # period, so its aliases would land in the window: the model must refuse and name the numbers.
    model = SpotModel(1.5, 0.3, window=32, numerics=Numerics(pupil_samples=32))
    seidel = np.full((2, 5), 4 * math.pi)
    seidel[0] = 0.1
    centres = np.full((2, 2), 15.5)
    pattern = r"N=32 \(extent 1\.1\d\d R\).*spot 1: \d\.\d\de-\d\d of its pupil energy.*32 px window"
    with pytest.raises(SamplingError, match=pattern):
        model(seidel, centres)
    with pytest.raises(SamplingError, match="N=32"):
        model.jacobian(seidel, centres)
    with pytest.raises(SamplingError, match="N=32"):
        model.check_sampling(seidel, centres)
    # The mild spot alone is accepted, and its aliasing fraction is reported below the tolerance.
    assert model.check_sampling(seidel[:1], centres[:1])[0] <= model.numerics.alias_tolerance


def test_empty_batch_returns_empty_arrays():
    model = SpotModel(1.5, 0.4)
    assert model(np.zeros((0, 5)), np.zeros((0, 2))).shape == (0, 32, 32)
    assert model.jacobian(np.zeros((0, 5)), np.zeros((0, 2))).shape == (0, 2, 32, 32)


# ---------------------------------------------------------------------------------------------
# Automatic pupil sampling (Numerics(pupil_samples="auto"))
# ---------------------------------------------------------------------------------------------
CORNER = np.full((1, 5), 4 * math.pi)  # a prior at the corner of the paper's range
AUTO = Numerics(pupil_samples="auto")


def test_explicit_pupil_samples_behave_as_before():
    # p = 2, w0/R = 0.5 at the default N = 96: the corner prior aliases 1.4e-4 of its energy and raises.
    model = SpotModel(2.0, 0.5)
    assert model.pupil_samples == 96 and not model.auto_sampling and model.numerics is model.requested_numerics
    with pytest.raises(SamplingError, match=r"N=96 .*raise pupil_samples"):
        model(CORNER, [[15.5, 15.5]])


def test_auto_picks_the_smallest_ladder_grid_that_samples_the_prior():
    # The window alone needs 40 px of alias-free field: N = 64 gives 68.9 px. The corner prior aliases
    # 5.8e-3, 1.4e-4 and 6.1e-6 of its energy at N = 64, 96, 128 and 1.7e-8 at 192 (tolerance 1e-6), so
    # the model moves to 192, says so, and renders exactly what an explicit N = 192 renders.
    from simulator.optics.numerics import PUPIL_LADDER

    assert PUPIL_LADDER == (64, 96, 128, 192, 256)
    model = SpotModel(2.0, 0.5, numerics=AUTO)
    assert model.auto_sampling and model.pupil_samples == 64 and "pupil_samples='auto' -> 64" in repr(model)
    mild = model(np.zeros((1, 5)), [[15.5, 15.5]])
    np.testing.assert_array_equal(mild, SpotModel(2.0, 0.5, numerics=Numerics(pupil_samples=64))(
        np.zeros((1, 5)), [[15.5, 15.5]]))
    image = model(CORNER, [[15.2, 16.1]])
    assert model.pupil_samples == 192 and model.numerics.pupil_samples == 192
    assert "pupil_samples='auto' -> 192" in repr(model)
    explicit = SpotModel(2.0, 0.5, numerics=Numerics(pupil_samples=192))
    np.testing.assert_array_equal(image, explicit(CORNER, [[15.2, 16.1]]))
    # The choice is kept: a mild spot afterwards renders on the same grid.
    np.testing.assert_array_equal(model(np.zeros((1, 5)), [[15.5, 15.5]]),
                                  explicit(np.zeros((1, 5)), [[15.5, 15.5]]))


def test_auto_builds_and_compiles_each_size_once():
    from simulator.backend import drjit_llvm

    drjit_llvm()
    import drjit as dr

    model = SpotModel(2.0, 0.5, numerics=AUTO)
    model.check_sampling(CORNER, [[15.5, 15.5]])
    assert sorted(model._states) == [64, 96, 128, 192]
    state = model._states[192]
    model(CORNER, [[15.5, 15.5]])
    model.jacobian(CORNER, [[15.5, 15.5]])
    assert _compiled_kernels(dr, lambda: model(CORNER * 0.9, [[14.5, 15.0]])) == 0
    assert _compiled_kernels(dr, lambda: model.jacobian(CORNER * 0.9, [[14.5, 15.0]])) == 0
    assert model._states[192] is state


def test_auto_raises_naming_the_prior_and_the_largest_grid():
    # |S_i| = 80 rad: 4.8e-4 of the energy aliases even at N = 256.
    model = SpotModel(1.5, 0.4, numerics=AUTO)
    prior = np.full((2, 5), 80.0)
    prior[0] = 0.0
    with pytest.raises(SamplingError, match=r"no grid of the ladder.*spot 1 \(Seidel \[80\. +80\..*N=256"):
        model(prior, [[15.5, 15.5]] * 2)
    with pytest.raises(ValueError, match="pupil_samples"):
        Numerics(pupil_samples="automatic")
