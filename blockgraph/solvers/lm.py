"""Levenberg–Marquardt loop over any problem that can linearise, step and evaluate cost.

The loop never touches GTSAM ``Values``: the problem linearises all factors in one vectorised
pass (:mod:`blockgraph.solvers.schur`) and GTSAM, when used, only eliminates the reduced system.

Damping: Marquardt scaling ``H + λ·diag(H)``. Acceptance by the gain ratio
``ρ = (F(x) - F(x ⊕ δ)) / (predicted decrease of the quadratic model)``: a step is accepted when
``ρ > 0``; then ``λ ← λ·max(1/3, 1 - (2ρ - 1)³)``, ``ν ← 2`` (Nielsen 1999); otherwise
``λ ← λ·ν``, ``ν ← 2ν``.

Convergence tests (F = cost, D = diag(H), g = gradient):

* ``GRADIENT``: ``max_i |g_i| / sqrt(D_i · 2F) <= gtol`` (cosine between residual and each
  Jacobian column, as MINPACK);
* ``STEP``: ``sqrt(Σ D_i δ_i²) <= xtol · (sqrt(2F) + xtol)`` (the step changes the whitened
  residual vector by a negligible amount);
* ``COST``: an accepted step decreased F by at most ``ftol · F``; or a rejected step changed F
  only at round-off level (``|ΔF| <= 1e-12 F``) while the model predicted at most
  ``ftol_flat · F`` (the optimum is reached to machine precision);
* ``MAX_ITERATIONS`` / ``DAMPING_LIMIT`` (λ exceeded ``lambda_max`` without an acceptable step).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum
from typing import Generic, Protocol, TypeVar

import numpy as np

from blockgraph.errors import InvalidInputError
from blockgraph.solvers.schur import NormalEquations, SchurStep

logger = logging.getLogger(__name__)

__all__ = [
    "Termination",
    "LMOptions",
    "LMReport",
    "LMProblem",
    "levenberg_marquardt",
    "ProgressCallback",
]

S = TypeVar("S")

_ROUNDOFF = 1e-12


class Termination(Enum):
    GRADIENT_CONVERGED = "gradient"
    STEP_CONVERGED = "step"
    COST_CONVERGED = "cost"
    MAX_ITERATIONS = "max_iterations"
    DAMPING_LIMIT = "damping_limit"

    @property
    def converged(self) -> bool:
        return self in (
            Termination.GRADIENT_CONVERGED,
            Termination.STEP_CONVERGED,
            Termination.COST_CONVERGED,
        )

    @property
    def phrase(self) -> str:
        """What the termination means, for people (the console); ``value`` stays the
        report.json contract (``"cost"``, ``"max_iterations"``...)."""
        return _TERMINATION_PHRASES[self]


_TERMINATION_PHRASES = {
    Termination.GRADIENT_CONVERGED: "converged (gradient below tolerance)",
    Termination.STEP_CONVERGED: "converged (step below tolerance)",
    Termination.COST_CONVERGED: "converged (cost change below tolerance)",
    Termination.MAX_ITERATIONS: "stopped at the iteration limit",
    Termination.DAMPING_LIMIT: "stopped at the damping limit (no step lowered the cost)",
}


@dataclass(frozen=True)
class LMOptions:
    max_iterations: int = 50
    # Marquardt damping λ·diag(H) competes with the small eigenvalues of weakly controlled
    # directions (the datum of a block with few GCPs): 1e-5 needed 6 iterations on a 20-scene
    # block where 1e-8 needs 3. A poor start raises λ by rejection within the first iteration.
    initial_lambda: float = 1e-8
    lambda_max: float = 1e12
    ftol: float = (
        1e-10  # relative cost; GTSAM's default relativeErrorTol is 1e-5, scipy's ftol 1e-8
    )
    xtol: float = 1e-10
    gtol: float = 1e-10
    ftol_flat: float = 1e-10

    def __post_init__(self) -> None:
        if self.max_iterations < 0:
            raise InvalidInputError(
                f"LMOptions.max_iterations must be >= 0, got {self.max_iterations}"
            )
        for name in ("initial_lambda", "lambda_max", "ftol", "xtol", "gtol", "ftol_flat"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise InvalidInputError(f"LMOptions.{name} must be finite and >= 0, got {v}")


@dataclass(frozen=True)
class LMReport:
    termination: Termination
    iterations: int
    initial_cost: float
    final_cost: float
    final_lambda: float
    linearize_s: float
    solve_s: float


#: ``callback(iteration, cost, lambda)`` after each accepted step.
ProgressCallback = Callable[[int, float, float], None]


class LMProblem(Protocol, Generic[S]):
    def linearize(self, state: S) -> NormalEquations: ...

    def cost(self, state: S) -> float | None:
        """Cost at a trial state, None if it cannot be evaluated (e.g. outside the RPC domain)."""
        ...

    def step(self, neq: NormalEquations, lam: float) -> SchurStep | None: ...

    def retract(self, state: S, step: SchurStep) -> S: ...


def _scaled_step_norm(neq: NormalEquations, step: SchurStep) -> float:
    db, dp = neq.diag()
    return float(np.sqrt(np.sum(db * step.d_b**2) + np.sum(dp * step.d_p**2)))


def _scaled_gradient(neq: NormalEquations) -> float:
    db, dp = neq.diag()
    d = np.concatenate([db, dp.ravel()])
    if d.size == 0:
        return 0.0
    return float(np.max(np.abs(neq.gradient) / np.sqrt(d)) / np.sqrt(max(2.0 * neq.cost, 1e-300)))


def levenberg_marquardt(
    problem: LMProblem[S],
    state: S,
    options: LMOptions = LMOptions(),
    callback: ProgressCallback | None = None,
) -> tuple[S, NormalEquations, LMReport]:
    """Run LM from ``state``; returns the final state, its normal equations and a report."""
    t_lin = t_sol = 0.0
    t0 = time.perf_counter()
    neq = problem.linearize(state)
    t_lin += time.perf_counter() - t0
    initial = cost = neq.cost
    lam, nu = options.initial_lambda, 2.0
    it = 0
    term = Termination.MAX_ITERATIONS
    while True:
        if _scaled_gradient(neq) <= options.gtol:
            term = Termination.GRADIENT_CONVERGED
            break
        if it >= options.max_iterations:
            term = Termination.MAX_ITERATIONS
            break
        accepted = False
        while lam <= options.lambda_max:
            t0 = time.perf_counter()
            step = problem.step(neq, lam)
            t_sol += time.perf_counter() - t0
            if step is None:
                lam, nu = lam * nu, nu * 2.0
                continue
            if _scaled_step_norm(neq, step) <= options.xtol * (np.sqrt(2.0 * cost) + options.xtol):
                term = Termination.STEP_CONVERGED
                break
            trial = problem.retract(state, step)
            t0 = time.perf_counter()
            new_cost = problem.cost(trial)
            t_lin += time.perf_counter() - t0
            pred = step.predicted_decrease
            rho = (cost - new_cost) / pred if new_cost is not None and pred > 0 else -1.0
            if new_cost is not None and (rho > 0 or (pred <= 0 and new_cost <= cost)):
                state, accepted = trial, True
                decrease = cost - new_cost
                lam *= max(1.0 / 3.0, 1.0 - (2.0 * min(rho, 1.0) - 1.0) ** 3) if rho > 0 else 1.0
                lam = max(lam, 1e-15)
                nu = 2.0
                it += 1
                t0 = time.perf_counter()
                neq = problem.linearize(state)
                t_lin += time.perf_counter() - t0
                cost = neq.cost
                logger.debug(
                    "LM iteration %d: cost %.6g, lambda %.3g, gain %.3f", it, cost, lam, rho
                )
                if callback is not None:
                    callback(it, cost, lam)
                # (not when rows entered the model's domain with the step: its decrease was
                # measured without them, and they have not been optimised yet)
                entered = bool(getattr(problem, "trial_rows_entered", False))
                if decrease <= options.ftol * max(cost + decrease, 1e-300) and not entered:
                    term = Termination.COST_CONVERGED
                break
            if (
                new_cost is not None
                and abs(cost - new_cost) <= _ROUNDOFF * cost
                and 0 <= pred <= options.ftol_flat * cost
            ):
                # the model promises nothing measurable and the cost only moves at round-off
                # level: further damping would just shrink the step to the xtol limit
                term = Termination.COST_CONVERGED
                break
            lam, nu = lam * nu, nu * 2.0
        else:
            term = Termination.DAMPING_LIMIT
            break
        if term is Termination.STEP_CONVERGED or term is Termination.COST_CONVERGED:
            break
        if not accepted:  # pragma: no cover - inner loop either accepts or sets a termination
            break
    return state, neq, LMReport(term, it, initial, cost, lam, t_lin, t_sol)
