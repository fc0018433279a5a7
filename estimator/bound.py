"""The Cramer-Rao lower bound (CRLB) of spot localization under the detector's Poisson-Gaussian noise.

Per spot the parameters are ``theta = (x, y, flux, background)``: the paraxial image point ``(x, y)`` in
window pixels (x = column, y = row, pixel centres at integers), the spot's total signal ``flux`` in
photo-electrons over the whole image plane (the data set's ``signal_e``) and the uniform ``background`` in
photo-electrons per pixel. The expected image is

    mu_k(theta) = flux * I_k(x, y; S) + background,

with ``I`` the pixel-integrated intensity of :class:`simulator.optics.SpotModel` for the Seidel vector
``S`` (normalised to 1 over the whole plane, so a window holds its energy fraction).

Noise model (``docs/noise.md``): pixel ``k`` reads ``d_k = Poisson(mu_k) + N(0, sigma_r^2)`` electrons.
The Fisher information uses the shifted-Poisson approximation (Huang et al., Nat. Methods 10, 653, 2013):
``d_k + sigma_r^2`` is treated as Poisson with mean ``mu_k + sigma_r^2``, which gives

    F_ij = sum_k  (d mu_k / d theta_i) (d mu_k / d theta_j) / (mu_k + sigma_r^2).

It matches the first two moments of the true distribution exactly (mean ``mu + sigma_r^2`` and variance
``mu + sigma_r^2`` of ``d + sigma_r^2``), so it is exactly the inverse covariance that the shifted-Poisson
maximum-likelihood fit (:mod:`estimator.mle`) reaches asymptotically, whatever the higher moments. The exact
Poisson-Gaussian information differs only where a pixel holds few electrons: per pixel it is larger by
5.7 %, 3.0 %, 1.5 % and 0.2 % at ``mu = 0.05, 2, 5, 20`` e- with ``sigma_r = 3`` e- (numerical integration,
``docs/bound-and-mle.md``), so the exact bound is a little lower (at most ~2.5 % in sigma for background-
dominated spots) and this bound is the slightly conservative one.

A known gain ``g`` (e- per ADU) rescales the data, not the information about parameters in electrons:
without quantisation the bound on ``(x, y)`` does not depend on it.

Numerics: the spot model may evaluate in float32 (the data set's default ``Numerics``); its intensities and
forward-mode derivatives are returned as float64 and everything here (Fisher sums and the 4 x 4 inversions)
is float64. float32 rounding of ``I`` and ``dI/dx`` is ~1e-6 of the peak, a relative change of the bound of
the same order.
"""
from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

__all__ = ["CramerRaoBound", "PARAMETERS", "crlb", "fisher_information", "covariance_from_fisher"]

PARAMETERS: tuple[str, ...] = ("x", "y", "flux", "background")
"""Order of the parameters in the Fisher and covariance matrices."""


@dataclasses.dataclass(frozen=True)
class CramerRaoBound:
    """The per-spot Cramer-Rao bound of ``(x, y, flux, background)``.

    Attributes
    ----------
    sigma_x, sigma_y : numpy.ndarray
        ``(B,)`` float64 bound on the standard deviation of an unbiased estimate of ``x`` and ``y``, px.
    sigma_r : numpy.ndarray
        ``(B,)`` ``sqrt(sigma_x**2 + sigma_y**2)``, px: the bound on the RMS of the distance error
        ``|xy_hat - xy|`` of an unbiased estimator.
    sigma_flux : numpy.ndarray
        ``(B,)`` bound on the flux, e-.
    sigma_background : numpy.ndarray
        ``(B,)`` bound on the background, e- per pixel.
    fisher : numpy.ndarray
        ``(B, 4, 4)`` Fisher information matrices in the order :data:`PARAMETERS` (units: the inverse
        products of px, e-, e- per pixel).
    covariance : numpy.ndarray
        ``(B, 4, 4)`` their inverses (the bound on the covariance); ``inf`` on the diagonal and ``nan``
        elsewhere where a Fisher matrix is singular (e.g. zero flux: the position is not identifiable).
    """

    sigma_x: np.ndarray
    sigma_y: np.ndarray
    sigma_r: np.ndarray
    sigma_flux: np.ndarray
    sigma_background: np.ndarray
    fisher: np.ndarray
    covariance: np.ndarray


def fisher_information(derivatives: np.ndarray, expected_e: np.ndarray, read_noise_e: Any) -> np.ndarray:
    """Shifted-Poisson Fisher information ``sum_k D_ik D_jk / (mu_k + sigma_r^2)``.

    Parameters
    ----------
    derivatives : numpy.ndarray
        ``(B, P, H, W)`` derivatives ``d mu / d theta_i`` in e- per unit of each parameter.
    expected_e : numpy.ndarray
        ``(B, H, W)`` expected photo-electrons ``mu`` per pixel, >= 0.
    read_noise_e : float or array_like
        Read noise sigma_r in e- rms, scalar or ``(B,)``, >= 0.

    Returns
    -------
    numpy.ndarray
        ``(B, P, P)`` float64 Fisher matrices. Pixels with ``mu + sigma_r^2 = 0`` carry no noise model
        and are given the variance floor ``1e-12`` e-^2 (they hold no information unless a derivative is
        non-zero there, which a model with zero expected value and zero read noise cannot have).
    """
    d = np.asarray(derivatives, dtype=np.float64)
    mu = np.asarray(expected_e, dtype=np.float64)
    s2 = np.broadcast_to(np.asarray(read_noise_e, dtype=np.float64) ** 2, (mu.shape[0],))
    var = np.maximum(mu + s2[:, None, None], 1e-12)
    b, p = d.shape[:2]
    flat = d.reshape(b, p, -1)
    return np.einsum("bik,bjk->bij", flat / var.reshape(b, 1, -1), flat)


def covariance_from_fisher(fisher: np.ndarray) -> np.ndarray:
    """Inverse of each ``(P, P)`` Fisher matrix in float64; singular ones give ``inf`` variances.

    The matrices are scaled to unit diagonal before inversion (an equilibration that keeps the 4 x 4
    inverse accurate although px, e- and e-/px differ by many orders of magnitude). A matrix whose
    equilibrated condition number exceeds 1e13 counts as singular.
    """
    f = np.asarray(fisher, dtype=np.float64)
    diag = np.einsum("bii->bi", f)
    ok = np.all(diag > 0, axis=1) & np.all(np.isfinite(f), axis=(1, 2))
    scale = np.where(ok[:, None], 1.0 / np.sqrt(np.where(diag > 0, diag, 1.0)), 1.0)
    g = f * scale[:, :, None] * scale[:, None, :]
    cond = np.full(f.shape[0], np.inf)
    if ok.any():
        cond[ok] = np.linalg.cond(g[ok])
    ok &= cond < 1e13
    cov = np.full_like(f, np.nan)
    idx = np.arange(f.shape[1])
    cov[:, idx, idx] = np.inf
    if ok.any():
        inv = np.linalg.inv(g[ok])
        cov[ok] = inv * scale[ok][:, :, None] * scale[ok][:, None, :]
    return cov


def _per_spot(name: str, value: Any, n: int, lo: float, low_open: bool = False) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim > 1 or (arr.ndim == 1 and arr.shape[0] != n):
        raise ValueError(f"{name}: shape {arr.shape} must be () or ({n},) (one value per spot)")
    arr = np.broadcast_to(arr, (n,))
    bad = ~np.isfinite(arr) | ((arr <= lo) if low_open else (arr < lo))
    if bad.any():
        k = int(np.argmax(bad))
        rng = f"({lo}, inf)" if low_open else f"[{lo}, inf)"
        raise ValueError(f"{name}: entry {k} is {arr[k]!r}; allowed range {rng}, finite")
    return np.array(arr)


def crlb(
    seidel: Any,
    centres: Any,
    signal_e: Any,
    background_e: Any,
    read_noise_e: Any,
    gain_e_per_adu: float = 1.0,
    model: Any = None,
    azimuth_rad: Any = None,
    **model_kwargs: Any,
) -> CramerRaoBound:
    """Cramer-Rao bound of ``(x, y, flux, background)`` for each spot, from the forward model.

    Parameters
    ----------
    seidel : array_like
        ``(B, 5)`` Seidel coefficients in radians ``[S1 spherical, S2 coma, S3 astigmatism, S4 defocus,
        S5 tilt]``.
    centres : array_like
        ``(B, 2)`` paraxial image points ``(x, y)`` in window pixels (x = column, pixel centres at integers).
    signal_e : float or array_like
        Total signal photo-electrons of each spot over the whole image plane, scalar or ``(B,)``, > 0.
    background_e : float or array_like
        Expected background photo-electrons per pixel, scalar or ``(B,)``, >= 0.
    read_noise_e : float or array_like
        Read noise in e- rms, scalar or ``(B,)``, >= 0.
    gain_e_per_adu : float
        Conversion gain, > 0. Accepted so a detector description passes as is; a known gain does not change
        the information about parameters in electrons (module notes), so the result does not depend on it.
    model : simulator.optics.SpotModel or simulator.optics.ForwardModel or None
        The spot model, or the forward model that made the windows (its :meth:`~simulator.optics.ForwardModel.spot_model`;
        its noise is not used: the noise enters as ``background_e`` and ``read_noise_e``); ``None`` builds the
        spot model of ``ForwardModel(**model_kwargs)``, the synthetic data set's optics for missing keys.
    azimuth_rad : float or array_like or None
        Field azimuth rotating the aberration frame (see ``SpotModel``); ``None`` is 0.
    **model_kwargs
        ``SpotModel`` arguments, only with ``model=None``.

    Returns
    -------
    CramerRaoBound
        Per-spot bounds in px (positions), e- (flux) and e- per pixel (background), float64.

    Raises
    ------
    ValueError
        Naming the argument, for a bad shape or a value out of range (also from ``SpotModel`` for
        non-finite Seidel vectors or centres, or a pupil sampling that cannot represent them).
    """
    if model is None:
        model = default_spot_model(**model_kwargs)
    elif model_kwargs:
        raise ValueError(f"model_kwargs {sorted(model_kwargs)} given together with model: pass one of them")
    else:
        from simulator.optics.forward import ForwardModel

        if isinstance(model, ForwardModel):
            model = model.spot_model()
    s = np.asarray(seidel, dtype=np.float64)
    if s.ndim != 2 or s.shape[1] != 5:
        raise ValueError(f"seidel: shape {s.shape} must be (B, 5) (S1..S5 in radians)")
    n = s.shape[0]
    flux = _per_spot("signal_e", signal_e, n, 0.0, low_open=True)
    bkg = _per_spot("background_e", background_e, n, 0.0)
    sigma = _per_spot("read_noise_e", read_noise_e, n, 0.0)
    _per_spot("gain_e_per_adu", gain_e_per_adu, 1, 0.0, low_open=True)
    intensity = model(s, centres, azimuth_rad)
    grad_xy = model.jacobian(s, centres, azimuth_rad, wrt=("x", "y"))
    mu = flux[:, None, None] * intensity + bkg[:, None, None]
    derivatives = np.concatenate(
        [flux[:, None, None, None] * grad_xy, intensity[:, None], np.ones_like(intensity)[:, None]], axis=1
    )
    fisher = fisher_information(derivatives, mu, sigma)
    cov = covariance_from_fisher(fisher)
    var = np.einsum("bii->bi", cov)
    sx, sy = np.sqrt(var[:, 0]), np.sqrt(var[:, 1])
    return CramerRaoBound(
        sigma_x=sx,
        sigma_y=sy,
        sigma_r=np.sqrt(var[:, 0] + var[:, 1]),
        sigma_flux=np.sqrt(var[:, 2]),
        sigma_background=np.sqrt(var[:, 3]),
        fisher=fisher,
        covariance=cov,
    )


def __getattr__(name: str) -> Any:
    if name == "DEFAULT_OPTICS":
        from simulator.optics.forward import ForwardModel

        return ForwardModel().optics()
    raise AttributeError(f"module 'estimator.bound' has no attribute {name!r}")


def default_spot_model(**model_kwargs: Any) -> Any:
    """The spot model of ``ForwardModel(**model_kwargs)``: the synthetic data set's optics and numerics for
    the keys not given (``DEFAULT_OPTICS``, imports the optics on call)."""
    from simulator.optics.forward import OPTICS_KEYS, ForwardModel

    allowed = {*OPTICS_KEYS, "numerics"}
    unknown = set(model_kwargs) - allowed
    if unknown:
        raise ValueError(f"model_kwargs: unknown SpotModel arguments {sorted(unknown)}; allowed: {sorted(allowed)}")
    if model_kwargs.get("numerics") is None:
        model_kwargs.pop("numerics", None)
    return ForwardModel(**model_kwargs).spot_model()
