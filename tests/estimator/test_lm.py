"""The shared Levenberg-Marquardt driver (``estimator.lm``) against ``scipy.optimize.least_squares`` on small
problems: exactly solvable least squares (linear, exponential decay, Rosenbrock) and a Poisson likelihood."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from estimator.lm import ABANDONED, CONVERGED, MAX_ITER, LMSettings, damped_step, levenberg_marquardt


class LeastSquares:
    """``B`` problems ``min ||f(theta, t) - y_b||^2`` for :func:`levenberg_marquardt` (no bounds)."""

    def __init__(self, f, jac, t, y):
        self.f, self.jac, self.t, self.y = f, jac, t, y

    def residual(self, idx, theta):
        return np.stack([self.f(th, self.t) - self.y[i] for i, th in zip(idx, theta)])

    def normal(self, idx, theta):
        j = np.stack([self.jac(th, self.t) for th in theta])
        r = self.residual(idx, theta)
        return np.einsum("bki,bkj->bij", j, j), -np.einsum("bki,bk->bi", j, r)

    def propose(self, idx, theta, step):
        return theta + step, np.abs(step).max(axis=1)

    def cost(self, idx, theta):
        r = self.residual(idx, theta)
        return np.einsum("bk,bk->b", r, r), None


TIGHT = LMSettings(max_iter=200, step_tol=1e-12)


def linear(th, t):
    return th[0] + th[1] * t + th[2] * t ** 2


def linear_jac(th, t):
    return np.stack([np.ones_like(t), t, t ** 2], axis=1)


def decay(th, t):
    return th[0] * np.exp(-th[1] * t) + th[2]


def decay_jac(th, t):
    e = np.exp(-th[1] * t)
    return np.stack([e, -th[0] * t * e, np.ones_like(t)], axis=1)


def rosenbrock(th, t):
    return np.array([10.0 * (th[1] - th[0] ** 2), 1.0 - th[0]])


def rosenbrock_jac(th, t):
    return np.array([[-20.0 * th[0], 10.0], [-1.0, 0.0]])


@pytest.mark.parametrize("f, jac, truth, starts", [
    (linear, linear_jac, [1.0, -2.0, 0.5], [[0.0, 0.0, 0.0], [5.0, 5.0, -5.0]]),
    (decay, decay_jac, [3.0, 0.7, 0.2], [[1.0, 0.3, 0.0], [5.0, 2.0, 1.0]]),
    (rosenbrock, rosenbrock_jac, [1.0, 1.0], [[-1.2, 1.0], [2.0, -1.0]]),
])
def test_exactly_solvable_least_squares_match_scipy(f, jac, truth, starts):
    """Noiseless data: the driver reaches the exact solution (cost ~0) from every start, as MINPACK's lm
    does; both agree to 1e-8."""
    t = np.linspace(0.0, 4.0, 12)
    starts = np.asarray(starts, dtype=float)
    y = np.tile(f(np.asarray(truth), t), (len(starts), 1))
    problem = LeastSquares(f, jac, t, y)
    cost0 = problem.cost(np.arange(len(starts)), starts)[0]
    result = levenberg_marquardt(problem, starts, cost0, TIGHT)
    assert np.all(result.status == CONVERGED)
    for k, start in enumerate(starts):
        ref = least_squares(lambda th: f(th, t) - y[k], start, jac=lambda th: jac(th, t), method="lm",
                            xtol=1e-15, ftol=1e-15, gtol=1e-15)
        np.testing.assert_allclose(result.theta[k], ref.x, rtol=0, atol=1e-8)
        np.testing.assert_allclose(result.theta[k], truth, rtol=0, atol=1e-8)


def test_noisy_least_squares_match_scipy_minimum():
    """Noisy exponential decays (a minimum with cost > 0), 6 problems in one batch: the same minimum as
    ``least_squares(method="lm")`` to 1e-7 and the same cost to 1e-10 relative."""
    rng = np.random.default_rng(4)
    t = np.linspace(0.0, 4.0, 20)
    truth = np.array([3.0, 0.7, 0.2])
    y = decay(truth, t)[None] + rng.normal(0.0, 0.05, (6, t.size))
    starts = np.tile([1.0, 0.3, 0.0], (6, 1))
    problem = LeastSquares(decay, decay_jac, t, y)
    result = levenberg_marquardt(problem, starts, problem.cost(np.arange(6), starts)[0], TIGHT)
    assert np.all(result.status == CONVERGED)
    for k in range(6):
        ref = least_squares(lambda th: decay(th, t) - y[k], starts[k], jac=lambda th: decay_jac(th, t),
                            method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
        np.testing.assert_allclose(result.theta[k], ref.x, rtol=0, atol=1e-7)
        np.testing.assert_allclose(result.cost[k], 2.0 * ref.cost, rtol=1e-10)


class PoissonPeak:
    """Poisson counts of ``v = A exp(-(t - c)^2 / 2 s^2) + b`` (s fixed), theta ``(c, A, b)``: cost ``-L``,
    Fisher-scoring normal equations, as in the MLE."""

    s = 1.3

    def __init__(self, t, counts):
        self.t, self.counts = t, counts

    def mean(self, theta):
        g = np.exp(-0.5 * ((self.t[None] - theta[:, :1]) / self.s) ** 2)
        return theta[:, 1:2] * g + theta[:, 2:3], g

    def normal(self, idx, theta):
        v, g = self.mean(theta)
        dv = np.stack([theta[:, 1:2] * g * (self.t[None] - theta[:, :1]) / self.s ** 2, g, np.ones_like(g)], axis=1)
        grad = np.einsum("bik,bk->bi", dv, self.counts[idx] / v - 1.0)
        return np.einsum("bik,bjk->bij", dv / v[:, None], dv), grad

    def propose(self, idx, theta, step):
        trial = theta + step
        trial[:, 1:] = np.maximum(trial[:, 1:], 0.1 * theta[:, 1:])
        return trial, np.abs(trial[:, 0] - theta[:, 0])

    def cost(self, idx, theta):
        v, _ = self.mean(theta)
        return (v - self.counts[idx] * np.log(v)).sum(axis=1), None


def test_poisson_likelihood_matches_scipy_on_deviance_residuals():
    """The Poisson MLE: the driver's Fisher-scoring LM and ``least_squares`` on the deviance residuals
    ``sign(c - v) sqrt(2 (c log(c / v) - (c - v)))`` (whose squared sum is the deviance, minimal at the
    same point) agree to 1e-6 on 5 noisy peaks."""
    rng = np.random.default_rng(8)
    t = np.arange(16.0)
    truth = np.array([7.3, 400.0, 5.0])
    problem = PoissonPeak(t, None)
    counts = rng.poisson(problem.mean(np.tile(truth, (5, 1)))[0]).astype(float)
    problem.counts = counts
    starts = np.tile([6.0, 250.0, 3.0], (5, 1))
    settings = LMSettings(max_iter=200, step_tol=1e-12, step_tol_on_accept=True, gain_tol=1e-14,
                          lam_min=1e-7, lam_max=1e10)
    result = levenberg_marquardt(problem, starts, problem.cost(np.arange(5), starts)[0], settings)
    assert np.all(result.status == CONVERGED)

    def deviance_residual(th, c):
        v = problem.mean(th[None])[0][0]
        term = np.where(c > 0, c * np.log(np.where(c > 0, c, 1.0) / v), 0.0) - (c - v)
        return np.sign(c - v) * np.sqrt(2.0 * np.maximum(term, 0.0))

    for k in range(5):
        ref = least_squares(deviance_residual, starts[k], args=(counts[k],), method="lm",
                            xtol=1e-15, ftol=1e-15, gtol=1e-15)
        np.testing.assert_allclose(result.theta[k], ref.x, rtol=1e-6, atol=1e-6)


def test_status_max_iter_abandoned_and_damped_step():
    """A problem still moving at ``max_iter`` is MAX_ITER, one whose trial ``valid`` rejects is ABANDONED
    (its start returned), a non-finite system is ABANDONED; ``damped_step`` with lambda = 0 solves the
    normal equations."""
    t = np.linspace(0.0, 4.0, 12)
    y = np.tile(decay(np.array([3.0, 0.7, 0.2]), t), (3, 1))
    problem = LeastSquares(decay, decay_jac, t, y)
    starts = np.array([[1.0, 0.3, 0.0], [1.0, 0.3, 0.0], [np.nan, 0.3, 0.0]])
    cost0 = problem.cost(np.arange(3), starts)[0]
    result = levenberg_marquardt(problem, starts, cost0, LMSettings(max_iter=2, step_tol=1e-12),
                                 valid=lambda idx, trial: idx != 1)
    assert list(result.status) == [MAX_ITER, ABANDONED, ABANDONED]
    np.testing.assert_array_equal(result.theta[1], starts[1])
    a = np.array([[[4.0, 1.0], [1.0, 3.0]]])
    g = np.array([[1.0, 2.0]])
    step, finite = damped_step(a, g, np.zeros(1))
    assert finite.all()
    np.testing.assert_allclose(step[0], np.linalg.solve(a[0], g[0]), rtol=1e-12)
