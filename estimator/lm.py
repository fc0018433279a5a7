"""One batched Levenberg-Marquardt driver for the fits of the package (``gfit``, ``mle``).

Each of ``B`` independent problems minimises its own cost ``C(theta)`` from its own start; one Python loop
runs over iterations, every array operation over the problems still active. Per iteration and problem:

1. ``A, g = problem.normal(idx, theta)``: the normal matrix (``J^T J`` of a least-squares fit, the Fisher
   matrix of a likelihood) and the descent direction ``g = -grad C / 2`` (``J^T r``; the score ``grad L``
   of a log-likelihood ``L = -C``).
2. The damped step ``(A + lambda diag A) step = g``, solved Jacobi-scaled (:func:`damped_step`): invariant
   to the units of each parameter and better conditioned. A system that is not finite abandons the
   problem (:data:`ABANDONED`).
3. Optionally (``gain_tol``) a problem whose predicted gain ``g . step`` is below ``gain_tol`` has
   converged at its current point (no trial).
4. ``trial, move = problem.propose(idx, theta, step)``: the bounded trial point and the size of its
   position move (whatever the problem calls the step that decides convergence); ``problem.valid``
   (optional) may abandon problems whose trial left the allowed region.
5. ``cost, state = problem.cost(idx, trial)``; the trial is accepted where the cost is finite and not
   above the current one (``problem.accept(idx, state)`` keeps whatever goes with it). ``lambda`` is
   multiplied by ``lam_down`` (floored at ``lam_min``) on acceptance and by ``lam_up`` on rejection.
6. Converged: the move is below ``step_tol`` (only for an accepted trial when ``step_tol_on_accept``,
   and only while ``lambda`` was at most ``step_tol_max_lambda``), or ``lambda`` exceeds ``lam_max`` (no
   downhill step left at float rounding).

A problem still active after ``max_iter`` iterations is :data:`MAX_ITER`. The driver returns the last
accepted point of every problem; what a fit returns for abandoned ones is the fit's choice.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Callable, Protocol

import numpy as np

__all__ = ["CONVERGED", "MAX_ITER", "ABANDONED", "LMSettings", "LMResult", "LMProblem", "damped_step",
           "levenberg_marquardt"]

CONVERGED, MAX_ITER, ABANDONED = 0, 1, 2


class LMProblem(Protocol):
    """What :func:`levenberg_marquardt` asks of a batch of problems (``idx``: the problems' indices)."""

    def normal(self, idx: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    def propose(self, idx: np.ndarray, theta: np.ndarray, step: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    def cost(self, idx: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, Any]: ...


@dataclasses.dataclass(frozen=True)
class LMSettings:
    """Iteration limit, damping schedule and stopping rules of :func:`levenberg_marquardt` (module notes)."""

    max_iter: int = 50
    step_tol: float = 1e-7
    step_tol_on_accept: bool = False
    step_tol_max_lambda: float = np.inf
    gain_tol: float | None = None
    lam0: float = 1e-3
    lam_down: float = 0.3
    lam_up: float = 10.0
    lam_min: float = 0.0
    lam_max: float = 1e12


@dataclasses.dataclass(frozen=True)
class LMResult:
    """``theta`` (B, P) the last accepted points, ``cost`` (B,) there, ``status`` (B,) int
    (:data:`CONVERGED`, :data:`MAX_ITER`, :data:`ABANDONED`), ``iterations`` (B,) trials evaluated (a
    problem converged by ``gain_tol`` stops without one), ``lam`` (B,) the final damping."""

    theta: np.ndarray
    cost: np.ndarray
    status: np.ndarray
    iterations: np.ndarray
    lam: np.ndarray


def damped_step(normal: np.ndarray, rhs: np.ndarray, lam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Solve ``(A + lambda diag A) step = g`` per problem in Jacobi-scaled form, ``(B, P)``, and whether
    each system was finite ``(B,)`` (a non-finite one gets a zero step). A non-positive diagonal entry is
    scaled by 1; a singular scaled system falls back to least squares."""
    p = normal.shape[1]
    diag = np.diagonal(normal, axis1=1, axis2=2)
    col = np.sqrt(np.where(diag > 0, diag, 1.0))
    lhs = normal / (col[:, :, None] * col[:, None, :]) + lam[:, None, None] * np.eye(p)
    scaled = rhs / col
    finite = np.isfinite(lhs).all(axis=(1, 2)) & np.isfinite(scaled).all(axis=1)
    if not finite.all():
        lhs[~finite] = np.eye(p)
        scaled[~finite] = 0.0
    try:
        sol = np.linalg.solve(lhs, scaled[:, :, None])[:, :, 0]
    except np.linalg.LinAlgError:
        sol = np.stack([np.linalg.lstsq(a, r, rcond=None)[0] for a, r in zip(lhs, scaled)])
    return sol / col, finite


def levenberg_marquardt(problem: LMProblem, theta0: np.ndarray, cost0: np.ndarray,
                        settings: LMSettings = LMSettings(),
                        valid: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None) -> LMResult:
    """Run the batched Levenberg-Marquardt iteration of the module notes from ``theta0`` (B, P) with its
    costs ``cost0`` (B,). ``valid(idx, trial) -> (n,) bool`` abandons the problems whose trial it rejects
    (before their cost is evaluated). ``problem.accept(idx, state)``, where the problem has it, receives
    the accepted problems and their part of the state that ``problem.cost`` returned."""
    s = settings
    theta = np.array(theta0, dtype=np.float64, copy=True)
    cost = np.array(cost0, dtype=np.float64, copy=True)
    b = theta.shape[0]
    lam = np.full(b, float(s.lam0))
    status = np.full(b, CONVERGED, dtype=np.int64)
    iterations = np.zeros(b, dtype=np.int64)
    accept_hook = getattr(problem, "accept", None)
    active = np.arange(b)
    for _ in range(s.max_iter):
        if active.size == 0:
            break
        a = active
        normal, rhs = problem.normal(a, theta[a])
        step, finite = damped_step(normal, rhs, lam[a])
        if not finite.all():
            status[a[~finite]] = ABANDONED
            a, step, rhs = a[finite], step[finite], rhs[finite]
        if s.gain_tol is not None:
            # Predicted gain below gain_tol: the current point is the optimum to the accuracy asked for.
            flat = np.einsum("bi,bi->b", rhs, step) < s.gain_tol
            if flat.any():
                a, step = a[~flat], step[~flat]
        if a.size == 0:
            active = a
            continue
        trial, move = problem.propose(a, theta[a], step)
        iterations[a] += 1
        if valid is not None:
            ok = np.asarray(valid(a, trial), dtype=bool)
            if not ok.all():
                status[a[~ok]] = ABANDONED
                a, trial, move = a[ok], trial[ok], move[ok]
            if a.size == 0:
                active = a
                continue
        c_trial, state = problem.cost(a, trial)
        accept = np.isfinite(c_trial) & (c_trial <= cost[a])
        acc = a[accept]
        theta[acc] = trial[accept]
        cost[acc] = c_trial[accept]
        if accept_hook is not None and acc.size:
            accept_hook(acc, None if state is None else state[accept])
        small = (move < s.step_tol) & (lam[a] <= s.step_tol_max_lambda)
        if s.step_tol_on_accept:
            small &= accept
        lam[a] = np.where(accept, np.maximum(lam[a] * s.lam_down, s.lam_min), lam[a] * s.lam_up)
        done = small | (lam[a] > s.lam_max)
        active = a[~done]
    status[active] = MAX_ITER
    return LMResult(theta, cost, status, iterations, lam)
