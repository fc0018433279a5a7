"""Physics of the spot model: closed forms, conservation laws, symmetries and sign conventions.

Every tolerance is derived in a comment from the numerics of the case (pupil grid, sub-pixel rule,
truncation of the Gaussian tail, energy left outside the window).  Intensities are compared relative to
their peak; centroids in pixels.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from psf_helpers import cog, peak_relative_error
from scipy.special import erf, j1

from simulator.optics import Numerics, SpotModel

F64 = dict(dtype="float64")
RNG_SEED = 20240611




# ---------------------------------------------------------------------------------------------
# Closed forms
# ---------------------------------------------------------------------------------------------
def gaussian_window(p: float, a: float, centre, window: int) -> np.ndarray:
    """Pixel-integrated Gaussian-beam focal spot, 1/e^2 radius w = 2 p / (pi a), unit total energy.

    I(x, y) = 2 / (pi w^2) exp(-2 r^2 / w^2) is separable, so each pixel is a product of two erf
    differences (exact, no quadrature).
    """
    w = 2.0 * p / (math.pi * a)
    edges = np.arange(window + 1) - 0.5

    def axis(c):
        return 0.5 * np.diff(erf(math.sqrt(2.0) * (edges - c) / w))

    return np.outer(axis(centre[1]), axis(centre[0]))


def airy_window(p: float, centre, window: int, nodes: int = 16) -> np.ndarray:
    """Pixel-integrated Airy pattern of a uniform unit-disc pupil, normalised so the plane sums to 1.

    With U(x) = integral_disc exp(-i pi rho.x / p) d^2rho = pi * 2 J1(v) / v, v = pi r / p, and
    integral |E|^2 = pi, the intensity |U|^2 / ((2p)^2 pi) is (pi / (4 p^2)) [2 J1(v) / v]^2.  Its plane
    integral is (pi / (4 p^2)) 2 pi (p / pi)^2 integral_0^inf 4 J1(v)^2 / v dv = (pi / (4 p^2)) 2 pi
    (p / pi)^2 * 2 = 1 (checked numerically in ``test_airy_closed_form_integrates_to_one``).  The
    intensity is band-limited to 1/p cycles per pixel, so ``nodes`` Gauss-Legendre nodes per pixel and
    axis integrate each pixel to round-off for p >= 1.
    """
    x, wts = np.polynomial.legendre.leggauss(nodes)
    x, wts = 0.5 * x, 0.5 * wts
    xs = (np.arange(window)[:, None] + x[None, :]).ravel()
    r = np.hypot((xs - centre[0])[None, :], (xs - centre[1])[:, None])
    v = math.pi * r / p
    safe = np.where(v > 1e-12, v, 1.0)
    f = np.where(v > 1e-12, 2.0 * j1(safe) / safe, 1.0)
    intensity = math.pi / (4.0 * p * p) * f * f
    w2 = np.outer(wts, wts)
    return (intensity.reshape(window, nodes, window, nodes) * w2[None, :, None, :]).sum(axis=(1, 3))


def test_airy_closed_form_integrates_to_one():
    # Rayleigh's encircled energy of the Airy pattern is 1 - J0(v)^2 - J1(v)^2 at v = pi r / p; the
    # radial integral of the closed form (with its pi / (4 p^2) prefactor) must reach it.  Gauss-Legendre
    # with 20 nodes on panels of 0.5 in v integrates the smooth, bounded integrand to ~1e-14; tolerance
    # 1e-12.  At v = 400 the plane integral is within 2e-3 of 1 (the r^-3 tail carries ~ 2 / (pi v)).
    from scipy.special import j0

    p, v_max = 2.0, 400.0
    x, wts = np.polynomial.legendre.leggauss(20)
    panels = np.arange(0.0, v_max, 0.5)
    v = (panels[:, None] + 0.25 * (x[None, :] + 1.0)).ravel()
    dv = np.tile(0.25 * wts, panels.size)
    r, dr = v * p / math.pi, dv * p / math.pi
    intensity = math.pi / (4 * p * p) * (2 * j1(v) / v) ** 2
    radial = float(np.sum(intensity * 2 * math.pi * r * dr))
    encircled = 1.0 - j0(v_max) ** 2 - j1(v_max) ** 2
    assert radial == pytest.approx(encircled, abs=1e-12)
    assert encircled == pytest.approx(1.0, abs=2e-3)


@pytest.mark.parametrize("p, a", [(2.0, 0.5), (3.0, 0.3)])
def test_psf_unaberrated_matches_gaussian_beam(p, a):
    # Untruncated Gaussian pupil (no stop): the grid ends where the amplitude falls to 1e-9, so U is
    # wrong by at most 1e-9 of its peak and the intensity by ~2e-9 of the peak; 6 Gauss-Legendre nodes
    # per pixel integrate a spot of w >= 2.5 px to < 1e-9 (measured 2e-10 and 4e-10).  The pupil grid
    # itself adds nothing: the Riemann sum of a Gaussian is spectrally exact and the alias period is
    # > 100 px.  Tolerance 4e-9 of the peak.
    numerics = Numerics(pupil_samples=64, subpixel=6, tail_amplitude=1e-9, **F64)
    model = SpotModel(p, a, window=32, stop=False, numerics=numerics)
    centre = np.array([15.3, 16.2])
    image = model(np.zeros((1, 5)), centre[None])[0]
    reference = gaussian_window(p, a, centre, 32)
    assert model.diffraction_radius_px == pytest.approx(2 * p / (math.pi * a), rel=1e-15)
    assert peak_relative_error(image, reference) < 4e-9


def _pupil_energy_exact(a: float) -> float:
    """integral over the unit disc of exp(-2 r^2 / a^2)."""
    return 0.5 * math.pi * a * a * (-math.expm1(-2.0 / (a * a)))


def test_psf_airy_matches_bessel_and_converges_in_n():
    # Uniform pupil with a hard stop: w0/R = 100 makes the amplitude vary by 1e-4 across the disc; a
    # radial Hankel integral of that pupil differs from the Airy form by < 7.5e-6 of the peak (first
    # order in 1/a^2 cancels at the peak after normalisation), below every bound used here.
    # This test isolates the shape: the image is rescaled from
    # the model's sampled pupil energy to the exact disc energy (see
    # ``test_psf_stop_window_holds_its_energy_fraction`` for the normalisation itself).  With the
    # area-coverage rim the residual falls at least like h^2 = (2/N)^2; measured 7e-5, 4e-5, 4e-6 for
    # N = 64, 128, 256, i.e. below 0.7 / N^2; the bound checked is 1 / N^2, and each doubling of N must
    # shrink the error.
    p, a = 2.0, 100.0
    centre = np.array([15.3, 16.2])
    reference = airy_window(p, centre, 32)
    errors = []
    for n in (64, 128, 256):
        model = SpotModel(p, a, window=32, stop=True,
                          numerics=Numerics(pupil_samples=n, subpixel=8, **F64))
        image = model(np.zeros((1, 5)), centre[None])[0]
        sampled_energy = model.grid.energy
        image = image * sampled_energy / _pupil_energy_exact(a)
        errors.append(peak_relative_error(image, reference))
        assert errors[-1] < 1.0 / n ** 2, (n, errors)
    assert errors[0] > errors[1] > errors[2], errors


def test_psf_stop_window_holds_its_energy_fraction():
    # docs/conventions.md: normalised by integral |E|^2, the continuous pupil energy.  The Airy window energy is
    # known from the closed form; at N = 128 the shape error is < 1/N^2 = 6e-5 of the peak (test
    # above), so the raw image must match the closed form to that bound and its window sum to 1e-3.
    p, a, n = 2.0, 100.0, 128
    centre = np.array([15.3, 16.2])
    reference = airy_window(p, centre, 32)
    model = SpotModel(p, a, window=32, stop=True, numerics=Numerics(pupil_samples=n, subpixel=8, **F64))
    image = model(np.zeros((1, 5)), centre[None])[0]
    assert image.sum() == pytest.approx(reference.sum(), abs=1e-3)
    assert peak_relative_error(image, reference) < 1.0 / n ** 2


# ---------------------------------------------------------------------------------------------
# Energy
# ---------------------------------------------------------------------------------------------
def test_energy_of_contained_spot_is_one():
    # The normalisation by the sampled pupil energy makes the discrete Parseval sum exact; an
    # unaberrated spot of w = 2.5 px leaves exp(-2 (15.5 / 2.5)^2) ~ 1e-33 outside a 32 px window, and
    # Gauss-Legendre pixel integrals (q = 4) of so smooth a spot are exact to ~1e-12.  Round-off of the
    # 1024-pixel sum is ~1e-14.  Tolerance 1e-10.
    model = SpotModel(2.0, 0.5, window=32, numerics=Numerics(pupil_samples=64, subpixel=4, **F64))
    windows = model(np.zeros((2, 5)), np.array([[15.5, 15.5], [14.2, 16.7]]))
    assert np.abs(windows.sum(axis=(1, 2)) - 1.0).max() < 1e-10


def test_energy_in_growing_window_converges_to_one():
    # An aberrated spot (coma, astigmatism, defocus) spreads over ~10 px: the energy outside a square
    # window of half-width L falls fast with L.  Window sums for L = 4 .. 32 px must increase towards 1,
    # and the 64 px window must hold all but 1e-9: the light beyond it comes from pupil radii whose
    # energy exp(-2 (rho/a)^2) is ~1e-14, and q = 4 Gauss-Legendre pixel integrals are exact to ~1e-12.
    seidel = np.array([[0.8, 2.5, -1.5, 1.0, 0.0]])
    sums = []
    for window in (8, 16, 32, 64):
        model = SpotModel(2.0, 0.5, window=window,
                          numerics=Numerics(pupil_samples=128, subpixel=4, **F64))
        centre = np.array([[window / 2 - 0.5 + 0.3, window / 2 - 0.5 - 0.2]])
        sums.append(float(model(seidel, centre).sum()))
    deficits = 1.0 - np.array(sums)
    assert np.all(np.diff(deficits) < 0), deficits
    assert deficits[0] > 1e-2, deficits  # the small window really does cut the spot
    assert abs(deficits[-1]) < 1e-9, deficits


# ---------------------------------------------------------------------------------------------
# Conventions and symmetries
# ---------------------------------------------------------------------------------------------
def _contained_model(window: int = 32, subpixel: int = 4) -> SpotModel:
    # p = 2, w0/R = 0.5: w = 2.5 px.  The intensity's spectrum at 1 cycle/px is the pupil
    # autocorrelation at a lag of 2p = 4 pupil radii, exp(-4^2 / (2 a^2)) = exp(-32) ~ 1e-14, so the
    # pixel-integrated CoG equals the continuous centroid to ~1e-13 px.
    return SpotModel(2.0, 0.5, window=window, numerics=Numerics(pupil_samples=96, subpixel=subpixel, **F64))


@pytest.mark.parametrize("s5", [-6.0, -1.3, 0.7, 5.0])
def test_tilt_moves_spot_by_s5_p_over_pi_along_x(s5):
    # A linear pupil phase shifts the MFT image exactly (the kernel is exp(-i pi rho.x / p)), so the
    # CoG moves by S5 p / pi up to the CoG pixelation bias (~1e-13 px, see _contained_model) and the
    # energy left outside the window (< 1e-20 with shifts <= 3.2 px).  Tolerance 1e-9 px (tighter than
    # the 1e-6 px the convention needs).
    model = _contained_model()
    centre = np.array([[15.4, 15.7]])
    seidel = np.array([[0.0, 0.0, 0.0, 0.0, s5]])
    shift = cog(model(seidel, centre))[0] - centre[0]
    np.testing.assert_allclose(shift, [s5 * model.p / math.pi, 0.0], rtol=0, atol=1e-9)


@pytest.mark.parametrize("azimuth", [0.9, -2.3, math.pi / 2])
def test_tilt_moves_spot_along_the_azimuth(azimuth):
    # Same physics as above with the aberration frame rotated: the shift is S5 p / pi (cos phi, sin phi).
    model = _contained_model()
    centre = np.array([[15.6, 15.2]])
    s5 = 4.0
    seidel = np.array([[0.0, 0.0, 0.0, 0.0, s5]])
    shift = cog(model(seidel, centre, azimuth_rad=[azimuth]))[0] - centre[0]
    expected = s5 * model.p / math.pi * np.array([math.cos(azimuth), math.sin(azimuth)])
    np.testing.assert_allclose(shift, expected, rtol=0, atol=1e-9)


def test_defocus_alone_moves_no_centroid():
    # Defocus is even in rho, so the intensity is point-symmetric about the paraxial point.  p = 1.5,
    # w0/R = 0.3 keeps even S4 = 4 pi inside the window (geometric image radius 2 S4 rho p / pi with
    # the beam's energy beyond rho = 1 only exp(-2/a^2) ~ 2e-10; measured energy outside <= 7e-11), and
    # the spectrum at 1 cycle/px is exp(-(2p)^2 / (2 a^2)) = exp(-50), so the pixel grid adds no bias.
    # The window's asymmetric cut then bounds the CoG error by (energy outside) x (~10 px) = 1e-9 px.
    model = SpotModel(1.5, 0.3, window=32, numerics=Numerics(pupil_samples=128, subpixel=4, **F64))
    s4 = np.linspace(-4 * math.pi, 4 * math.pi, 9)
    seidel = np.zeros((s4.size, 5))
    seidel[:, 3] = s4
    centres = np.tile([15.3, 15.8], (s4.size, 1))
    windows = model(seidel, centres)
    assert 1.0 - windows.sum(axis=(1, 2)).min() < 1e-10
    np.testing.assert_allclose(cog(windows), centres, rtol=0, atol=1e-9)


@pytest.mark.parametrize("stop", [False, True])
@pytest.mark.parametrize("term", [0, 3])
def test_even_aberrations_move_no_centroid_in_a_symmetric_window(stop, term):
    # Spherical (S1) and defocus (S4) alone, over the full range [-4 pi, 4 pi], with and without the
    # stop: the midpoint pupil grid is symmetric under rho -> -rho, so the sampled intensity is exactly
    # point-symmetric about the paraxial point; in a window centred on it the CoG is the centre up to
    # round-off of sums of ~1e3 terms (1e-13 px), whatever light the window cuts off.  Tolerance 1e-11.
    if stop:
        model = SpotModel(1.0, 50.0, window=32, stop=True,
                          numerics=Numerics(pupil_samples=128, subpixel=2, **F64))
    else:
        model = SpotModel(1.0, 0.4, window=32, numerics=Numerics(pupil_samples=128, subpixel=2, **F64))
    values = np.array([-4 * math.pi, -3.0, 2.0, 4 * math.pi])
    seidel = np.zeros((values.size, 5))
    seidel[:, term] = values
    centres = np.full((values.size, 2), 15.5)
    np.testing.assert_allclose(cog(model(seidel, centres)), centres, rtol=0, atol=1e-11)


@pytest.mark.parametrize("stop", [False, True])
def test_twin_image_has_identical_intensity(stop):
    # (S1, S2, S3, S4, S5) -> (-S1, S2, -S3, -S4, S5) maps Phi(rho) to -Phi(-rho), i.e. E to
    # conj(E(-rho)) for the symmetric pupil, hence U to conj(U): |U|^2 is unchanged.  The midpoint grid
    # is symmetric, so the sampled model keeps this to round-off (~1e-15 relative per sample, summed
    # over N^2 terms); tolerance 1e-12 of the peak.
    rng = np.random.default_rng(RNG_SEED)
    b = 4
    if stop:
        model = SpotModel(1.5, 2.0, window=32, stop=True, numerics=Numerics(pupil_samples=96, subpixel=2, **F64))
        seidel = rng.uniform(-3.0, 3.0, (b, 5))
    else:
        model = SpotModel(1.5, 0.4, window=32, numerics=Numerics(pupil_samples=96, subpixel=2, **F64))
        seidel = rng.uniform(-4 * math.pi, 4 * math.pi, (b, 5))
    centres = 15.5 + rng.uniform(-3.0, 3.0, (b, 2))
    azimuth = rng.uniform(-math.pi, math.pi, b)
    twin = seidel * np.array([-1.0, 1.0, -1.0, -1.0, 1.0])
    image = model(seidel, centres, azimuth_rad=azimuth)
    image_twin = model(twin, centres, azimuth_rad=azimuth)
    assert peak_relative_error(image_twin, image) < 1e-12


@pytest.mark.parametrize("stop", [False, True])
def test_azimuth_quarter_turn_rotates_the_window(stop):
    # The aberration frame at azimuth phi is the phi = 0 frame rotated by phi.  For a spot centred on
    # the window centre c, a quarter turn maps pixel (x, y) to (c + (c - y), c + (x - c)) exactly, and
    # the square pupil grid (and its stop coverage) maps onto itself, so the sampled images agree to
    # round-off: image_phi[row, col] = image_0[W - 1 - col, row].  Half a turn flips both axes.
    # Coma and astigmatism make the spot asymmetric enough that a wrong rotation sense would fail.
    if stop:
        model = SpotModel(1.5, 2.0, window=32, stop=True, numerics=Numerics(pupil_samples=96, subpixel=2, **F64))
    else:
        model = SpotModel(1.5, 0.4, window=32, numerics=Numerics(pupil_samples=96, subpixel=2, **F64))
    seidel = np.array([[0.5, 3.0, 1.2, -0.4, 1.0]] * 3)
    centres = np.full((3, 2), 15.5)
    images = model(seidel, centres, azimuth_rad=[0.0, math.pi / 2, math.pi])
    w = model.window
    rows, cols = np.mgrid[0:w, 0:w]
    quarter = images[0][w - 1 - cols, rows]
    assert peak_relative_error(quarter, images[0]) > 0.1  # the spot is not rotation invariant
    assert peak_relative_error(images[1], quarter) < 1e-12
    assert peak_relative_error(images[2], images[0][::-1, ::-1]) < 1e-12


def test_azimuth_rotates_the_coma_centroid_shift():
    # For a contained spot the CoG shift is (p / pi) <grad Phi> over |E|^2, a vector that turns with the
    # aberration frame.  Any azimuth (not only quarter turns) must rotate the phi = 0 shift; the square
    # pupil grid breaks rotation symmetry only through the Riemann sum of a Gaussian (spectrally
    # accurate) and the CoG pixelation bias is ~1e-13 px (see _contained_model).  Tolerance 1e-8 px.
    model = _contained_model()
    phis = np.array([0.0, 0.4, 2.2, -1.1])
    seidel = np.tile([0.0, 2.0, 0.0, 0.0, 0.0], (phis.size, 1))
    centres = np.tile([15.5, 15.5], (phis.size, 1))
    shifts = cog(model(seidel, centres, azimuth_rad=phis)) - centres
    assert np.hypot(*shifts[0]) > 0.1  # coma moves the centroid
    rot = np.stack([np.stack([np.cos(phis), -np.sin(phis)], -1), np.stack([np.sin(phis), np.cos(phis)], -1)], -2)
    expected = rot @ shifts[0]
    np.testing.assert_allclose(shifts, expected, rtol=0, atol=1e-8)
