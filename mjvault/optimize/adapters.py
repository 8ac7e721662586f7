"""Thin adapters over pycma and scipy's SLSQP that know nothing about vaults.

The vault problem reaches them as a batch evaluator: a list of points → a list of
(objective, constraint vector g) with g ≤ 0 feasible. Both adapters are deterministic
for a given seed and picklable between generations (for checkpoints).
"""

from __future__ import annotations

import dataclasses
import math

import cma
import numpy as np
import scipy.optimize

FD_STEP = 1e-5  # forward-difference step for SLSQP gradients, in the problem's units


class _Normal:
    """pycma's `randn(n, dim)` drawn from an explicit, picklable Generator."""

    def __init__(self, seed: int):
        self.rng = np.random.default_rng(seed)

    def __call__(self, *shape):
        return self.rng.standard_normal(shape)


def summed_violation(g) -> float:
    """Σ max(g, 0): how far outside the constraints g ≤ 0 a point is, all counted."""
    return float(np.sum(np.maximum(np.asarray(g, dtype=float), 0.0)))


def penalised(f: float, g, penalty: float, allowance: float = 0.0) -> float:
    """f + penalty × max(Σ max(g, 0) − allowance, 0).

    With no allowance: ranks feasible points by f, infeasible ones behind. An allowance
    (the ε of ε-constrained methods) ranks every point whose summed violation is within
    it by f alone.
    """
    return f + penalty * max(summed_violation(g) - allowance, 0.0)


class CMAES:
    """Seeded CMA-ES (pycma) with a fixed evaluation budget; ask/tell only."""

    def __init__(self, x0, sigma0: float, *, seed: int, popsize: int, max_evaluations: int):
        self.max_evaluations = max_evaluations
        self.es = cma.CMAEvolutionStrategy(
            np.asarray(x0, dtype=float), sigma0,
            {"seed": seed, "popsize": popsize, "maxfevals": max_evaluations,
             "verbose": -9, "tolfun": 1e-9, "tolx": 1e-10, "randn": _Normal(seed)},
        )

    def stop(self) -> bool:
        # pycma's own maxfevals test lets a run go one population past the budget.
        over = self.es.countevals + self.es.popsize > self.max_evaluations
        return over or bool(self.es.stop())

    def extend(self, max_evaluations: int) -> None:
        """Raise the evaluation budget (continuing a run that stopped on it)."""
        self.max_evaluations = max_evaluations
        self.es.opts["maxfevals"] = max_evaluations
        if self.es.countiter > 0:  # pycma re-checks within an iteration only when told to
            self.es.stop(check_in_same_iteration=True)

    def ask(self) -> list[np.ndarray]:
        return self.es.ask()

    def tell(self, xs, fs) -> None:
        self.es.tell(xs, list(fs))

    @property
    def generation(self) -> int:
        return self.es.countiter

    @property
    def evaluations(self) -> int:
        return self.es.countevals

    @property
    def sigma(self) -> float:
        return float(self.es.sigma)


@dataclasses.dataclass(frozen=True)
class PolishResult:
    x: np.ndarray  # best feasible point visited (the start if none is better)
    f: float
    visited: int  # distinct points evaluated


def slsqp_polish(batch, x0, *, maxiter: int, feasibility_tol: float,
                 fd_step: float = FD_STEP) -> PolishResult:
    """Minimise f subject to g ≤ 0 with SLSQP from a feasible x0.

    batch(points) → [(f, g), ...] or [(f, g, violation), ...]. Gradients by forward
    differences, each batch of n + 1 points evaluated together. SLSQP can claim success
    at an infeasible point, so every visited point is re-checked and the best one with
    violation ≤ feasibility_tol is returned (x0 itself when nothing visited is better).
    The violation is max g unless batch names its own (e.g. the problem's authoritative
    check, when g is a smoothed stand-in for it).
    """
    x0 = np.asarray(x0, dtype=float)
    n = len(x0)
    cache: dict[bytes, tuple[float, np.ndarray, float]] = {}

    def get(points):
        todo = []
        for p in points:
            if p.tobytes() not in cache and all(p.tobytes() != q.tobytes() for q in todo):
                todo.append(p)
        for p, value in zip(todo, batch(todo) if todo else ()):
            f, g = float(value[0]), np.asarray(value[1], dtype=float)
            violation = float(value[2]) if len(value) > 2 else float(np.max(g, initial=-math.inf))
            cache[p.tobytes()] = (f, g, violation)
        return [cache[p.tobytes()] for p in points]

    def around(x):
        x = np.asarray(x, dtype=float)
        return get([x] + [x + fd_step * e for e in np.eye(n)])

    def fun(x):
        return get([np.asarray(x, dtype=float)])[0][0]

    def jac(x):
        vals = around(x)
        return np.array([(v[0] - vals[0][0]) / fd_step for v in vals[1:]])

    def cons(x):
        return -get([np.asarray(x, dtype=float)])[0][1]

    def cons_jac(x):
        vals = around(x)
        return -np.array([(v[1] - vals[0][1]) / fd_step for v in vals[1:]]).T

    f0 = fun(x0)
    if maxiter > 0:
        scipy.optimize.minimize(
            fun, x0, jac=jac, method="SLSQP",
            constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac}],
            options={"maxiter": maxiter, "ftol": 1e-9},
        )
    best_x, best_f = x0, f0
    for key, (f, _, violation) in cache.items():
        if violation <= feasibility_tol and f < best_f:
            best_x, best_f = np.frombuffer(key, dtype=float).copy(), f
    return PolishResult(best_x, best_f, len(cache))
