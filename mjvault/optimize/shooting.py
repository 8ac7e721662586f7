"""Direct multiple shooting, independent of what is integrated.

The horizon [0, T] is cut into intervals at fixed node times t_0 = 0 < t_1 < … < t_K;
the last interval runs from t_K to the final time T, itself a variable. The states
at the nodes s_1 … s_K are variables beside the controls u and T, and each interval
is one short integration from its own node state; the defects (the end of interval
k minus s_{k+1}) are equality constraints. At a solution with zero defects the
intervals join into one trajectory, which single shooting from s_0 reproduces; away
from it every integration is short, so the problem's Jacobian is well conditioned
where the whole-horizon one is not (Bock & Plitt 1984).

A `Model` says how to integrate one interval and how to score the joined pieces:

- `interval(k, state, u, t0, t1)` → a piece (anything) or None where the interval
  cannot be integrated (the model's own failure, e.g. a pole that cannot hold);
- `end_state(piece)` → the state at the interval's end (n_state,);
- `score(pieces, u, T)` → (objective to minimise, equality residuals (terminal
  conditions), inequality values g ≤ 0), fixed lengths for every point.

The Jacobian is by forward differences that follow the structure: a node state or
the final time changes one piece, which alone is integrated again; a control
coordinate changes all of them. Where a perturbed point fails the difference is taken
backward. SLSQP (scipy) or IPOPT (through CasADi, optional; a limited-memory
Hessian) solves the lifted problem on the same points and Jacobians.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any, Protocol

import numpy as np
import scipy.optimize

FD_STEP = 1e-6  # forward-difference step in the scaled variables
# IPOPT's quasi-Newton memory: at least the problem's size (a full-memory BFGS); on
# the brachistochrone test (23 variables) 6 and 20 stop at 500 iterations, 50 converges in 31.
IPOPT_HISTORY = 50
FAILED = 10.0  # defect and constraint values of a point whose integration failed
# An iterate is feasible for the lifted problem within this violation (defects and
# g): IPOPT's `constr_viol_tol` here, so that both solvers' best iterates
# (`Solution.best`) mean the same.
FEASIBLE_VIOLATION = 1e-8


class Model(Protocol):
    n_state: int
    n_controls: int

    def interval(self, k: int, state: np.ndarray, u: np.ndarray, t0: float,
                 t1: float) -> Any | None: ...

    def end_state(self, piece) -> np.ndarray: ...

    def score(self, pieces: list, u: np.ndarray, t_final: float
              ) -> tuple[float, np.ndarray, np.ndarray]: ...

    # Optional: `relevant_controls(t0, t1)`, the indices of u that an interval over
    # [t0, t1] depends on (controls of local support); without it, all of u.


@dataclasses.dataclass(frozen=True)
class Layout:
    """Where each variable lives in the scaled vector z = [u, s_1 … s_K, T].

    node_times: t_0 = 0 … t_K; state_scale: each state entry is s / scale in z;
    u_bounds and t_bounds: box bounds of the controls and of T (T > t_K).
    """

    node_times: tuple[float, ...]
    state_scale: tuple[float, ...]
    n_controls: int
    u_bounds: tuple[float, float] = (-np.inf, np.inf)
    t_bounds: tuple[float, float] = (0.0, np.inf)

    @property
    def intervals(self) -> int:  # K + 1 pieces, the last one to T
        return len(self.node_times)

    @property
    def n_state(self) -> int:
        return len(self.state_scale)

    @property
    def size(self) -> int:
        return self.n_controls + self.n_state * (self.intervals - 1) + 1

    def split(self, z):
        z = np.asarray(z, dtype=float)
        nu, ns = self.n_controls, self.n_state
        u = z[:nu]
        states = z[nu:-1].reshape(self.intervals - 1, ns) * np.asarray(self.state_scale)
        return u, states, float(z[-1])

    def join(self, u, states, t_final) -> np.ndarray:
        states = np.asarray(states, dtype=float).reshape(self.intervals - 1, self.n_state)
        return np.concatenate([np.asarray(u, dtype=float),
                               (states / np.asarray(self.state_scale)).ravel(), [float(t_final)]])

    def bounds(self) -> list[tuple[float | None, float | None]]:
        def finite(v):
            return None if not math.isfinite(v) else float(v)

        lo, hi = (finite(v) for v in self.u_bounds)
        tlo, thi = (finite(v) for v in self.t_bounds)
        return ([(lo, hi)] * self.n_controls
                + [(None, None)] * (self.n_state * (self.intervals - 1)) + [(tlo, thi)])

    def owner(self, i: int) -> int | None:
        """The piece that variable i alone changes (None: a control, which changes all)."""
        nu, ns = self.n_controls, self.n_state
        if i < nu:
            return None
        if i == self.size - 1:
            return self.intervals - 1
        return (i - nu) // ns + 1


@dataclasses.dataclass
class Point:
    """The problem at one z: objective f, equalities (defects then terminal) and g ≤ 0."""

    z: np.ndarray
    f: float
    eq: np.ndarray
    ineq: np.ndarray
    pieces: list
    failed: bool

    @property
    def defect(self) -> float:
        return float(np.max(np.abs(self.eq), initial=0.0))

    @property
    def violation(self) -> float:
        return max(self.defect, float(np.max(self.ineq, initial=0.0)), 0.0)


class MultipleShooting:
    """The lifted problem of `model` on `layout`, its structured Jacobian, and its solve."""

    def __init__(self, model: Model, layout: Layout, initial_state, *, fd_step: float = FD_STEP):
        self.model = model
        self.layout = layout
        self.s0 = np.asarray(initial_state, dtype=float)
        self.scale = np.asarray(layout.state_scale, dtype=float)
        self.fd_step = fd_step
        self._shapes: tuple[int, int] | None = None  # (equalities, inequalities) of score
        self._pieces: dict[tuple, Any] = {}
        self._points: dict[bytes, Point] = {}
        self._jacobians: dict[bytes, tuple] = {}
        self.evaluations = 0  # points scored
        self.integrations = 0  # pieces integrated
        self.iterations = 0  # Jacobians built (the solver's iterations, SLSQP's line-search ends)

    # -- one point ---------------------------------------------------------------------

    def _piece(self, k, state, u, t_final):
        times = self.layout.node_times
        t1 = times[k + 1] if k + 1 < len(times) else t_final
        # Controls of local support (free controls) key an interval by the part of u it
        # reads, so perturbing one knot integrates only the intervals it reaches.
        relevant = getattr(self.model, "relevant_controls", None)
        uk = u if relevant is None else u[relevant(times[k], t1)]
        key = (k, state.tobytes(), uk.tobytes(), float(t1))
        if key not in self._pieces:
            if len(self._pieces) > 20000:
                self._pieces.clear()
            self.integrations += 1
            self._pieces[key] = self.model.interval(k, state, u, times[k], t1)
        return self._pieces[key]

    def point(self, z) -> Point:
        z = np.asarray(z, dtype=float)
        key = z.tobytes()
        if key in self._points:
            return self._points[key]
        if len(self._points) > 5000:
            self._points.clear()
        self.evaluations += 1
        u, states, t_final = self.layout.split(z)
        starts = [self.s0] + list(states)
        pieces = [self._piece(k, s, u, t_final) for k, s in enumerate(starts)]
        n_defects = self.layout.n_state * (self.layout.intervals - 1)
        if any(p is None for p in pieces):
            if self._shapes is None:
                raise ValueError("the first point scored cannot be integrated")
            point = Point(z, FAILED, np.full(n_defects + self._n_eq(), FAILED),
                          np.full(self._n_ineq(), FAILED), pieces, True)
        else:
            defects = [(self.model.end_state(p) - s) / self.scale
                       for p, s in zip(pieces[:-1], states)]
            f, eq, ineq = self.model.score(pieces, u, t_final)
            self._shapes = (len(eq), len(ineq))
            point = Point(z, float(f), np.concatenate(defects + [np.asarray(eq, dtype=float)]),
                          np.asarray(ineq, dtype=float), pieces, False)
        self._points[key] = point
        return point

    def _n_eq(self):
        return self._shapes[0]

    def _n_ineq(self):
        return self._shapes[1]

    # -- the Jacobian ------------------------------------------------------------------

    def jacobian(self, z):
        """(∇f, ∂eq/∂z, ∂ineq/∂z) at z by forward differences (backward where the
        forward point fails)."""
        z = np.asarray(z, dtype=float)
        key = z.tobytes()
        if key in self._jacobians:
            return self._jacobians[key]
        if len(self._jacobians) > 50:
            self._jacobians.clear()
        self.iterations += 1
        p0 = self.point(z)
        n = len(z)
        h = self.fd_step
        grad = np.zeros(n)
        jeq = np.zeros((len(p0.eq), n))
        jin = np.zeros((len(p0.ineq), n))
        for i in range(n):
            for sign in (1.0, -1.0):
                zi = z.copy()
                zi[i] += sign * h
                pi = self.point(zi)
                if not pi.failed:
                    break
            if pi.failed or p0.failed:
                continue
            step = sign * h
            grad[i] = (pi.f - p0.f) / step
            jeq[:, i] = (pi.eq - p0.eq) / step
            jin[:, i] = (pi.ineq - p0.ineq) / step
        self._jacobians[key] = (grad, jeq, jin)
        return grad, jeq, jin

    # -- the solve ---------------------------------------------------------------------

    def solve(self, z0, *, maxiter: int = 2000, ftol: float = 1e-10,
              deadline_s: float | None = None, callback=None,
              solver: str = "slsqp") -> Solution:
        """SLSQP (or IPOPT, solver="ipopt") from z0; returns the last iterate and the
        solver's verdict.

        deadline_s: wall seconds after which the solve stops at its current iterate.
        callback(point): after each iteration.
        """
        if solver not in ("slsqp", "ipopt"):
            raise ValueError(f"solver: unknown {solver!r} (slsqp or ipopt)")
        start = time.perf_counter()
        z0 = np.asarray(z0, dtype=float)
        first = self.point(z0)
        if first.failed:
            raise ValueError("the starting point cannot be integrated")
        if solver == "ipopt":
            return self._solve_ipopt(z0, first, start, maxiter=maxiter, tol=ftol,
                                     deadline_s=deadline_s, callback=callback)
        last = {"z": z0}

        class _Deadline(Exception):
            pass

        def fun(z):
            return self.point(z).f

        def grad(z):
            return self.jacobian(z)[0]

        def eq(z):
            return self.point(z).eq

        def eq_jac(z):
            return self.jacobian(z)[1]

        def ineq(z):
            return -self.point(z).ineq  # SLSQP's c(z) ≥ 0

        def ineq_jac(z):
            return -self.jacobian(z)[2]

        best = BestIterate()

        def on_iteration(z):
            last["z"] = np.array(z, dtype=float)
            best.note(self.point(z))
            if callback is not None:
                callback(self.point(z))
            if deadline_s is not None and time.perf_counter() - start > deadline_s:
                raise _Deadline

        message, success, nit = "deadline", False, None
        try:
            res = scipy.optimize.minimize(
                fun, z0, jac=grad, method="SLSQP", bounds=self.layout.bounds(),
                constraints=[{"type": "eq", "fun": eq, "jac": eq_jac},
                             {"type": "ineq", "fun": ineq, "jac": ineq_jac}],
                callback=on_iteration, options={"maxiter": maxiter, "ftol": ftol})
            last["z"] = np.asarray(res.x, dtype=float)
            message, success, nit = str(res.message), bool(res.success), int(res.nit)
        except _Deadline:
            pass
        point = self.point(last["z"])
        return Solution(point, success, message, nit, time.perf_counter() - start,
                        self.evaluations, self.integrations, self.iterations,
                        best.better_than(point))

    def _solve_ipopt(self, z0, first: Point, start: float, *, maxiter, tol, deadline_s,
                     callback) -> Solution:
        """IPOPT (interior point, limited-memory Hessian) through CasADi on the same
        points and Jacobians: f, then g = [eq; ineq] with eq = 0 and ineq ≤ 0."""
        import casadi

        n = len(z0)
        n_eq, n_in = len(first.eq), len(first.ineq)
        seen = {"jacobians": self.iterations}
        best = BestIterate()

        def on_jacobian(z):
            best.note(self.point(z))
            if callback is not None and self.iterations > seen["jacobians"]:
                seen["jacobians"] = self.iterations
                callback(self.point(z))

        def values(z):
            p = self.point(z)
            return np.array([p.f]), np.concatenate([p.eq, p.ineq])

        def jacobians(z):
            grad, jeq, jin = self.jacobian(z)
            on_jacobian(z)
            return grad[None, :], np.vstack([jeq, jin])

        blocks = _ipopt_functions(casadi, n, 1 + n_eq + n_in, values, jacobians)
        x = casadi.MX.sym("z", n)
        fg = blocks(x)
        lbx, ubx = zip(*[(-np.inf if lo is None else lo, np.inf if hi is None else hi)
                         for lo, hi in self.layout.bounds()])
        opts = {"ipopt.hessian_approximation": "limited-memory", "ipopt.max_iter": maxiter,
                "ipopt.tol": tol, "ipopt.constr_viol_tol": FEASIBLE_VIOLATION,
                "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                "ipopt.limited_memory_max_history": max(IPOPT_HISTORY, n)}
        if deadline_s is not None:
            opts["ipopt.max_wall_time"] = float(deadline_s)
        nlp = casadi.nlpsol("vault", "ipopt", {"x": x, "f": fg[0], "g": fg[1:]}, opts)
        r = nlp(x0=z0, lbx=list(lbx), ubx=list(ubx),
                lbg=np.r_[np.zeros(n_eq), np.full(n_in, -np.inf)],
                ubg=np.zeros(n_eq + n_in))
        stats = nlp.stats()
        status = str(stats.get("return_status"))
        success = status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
        point = self.point(np.asarray(r["x"], dtype=float).ravel())
        return Solution(point, success, status, int(stats.get("iter_count", 0)),
                        time.perf_counter() - start, self.evaluations, self.integrations,
                        self.iterations, best.better_than(point))


def _ipopt_functions(casadi, n, m, values, jacobians):
    """A CasADi function z → [f; g] (m rows) whose Jacobian is `jacobians` (dense)."""

    class Jacobian(casadi.Callback):
        def __init__(self, name):
            casadi.Callback.__init__(self)
            self.construct(name, {})

        def get_n_in(self):
            return 2

        def get_n_out(self):
            return 1

        def get_sparsity_in(self, i):
            return casadi.Sparsity.dense(n, 1) if i == 0 else casadi.Sparsity.dense(m, 1)

        def get_sparsity_out(self, i):
            return casadi.Sparsity.dense(m, n)

        def eval(self, arg):
            grad, jg = jacobians(np.asarray(arg[0], dtype=float).ravel())
            return [casadi.DM(np.vstack([grad, jg]))]

    class Values(casadi.Callback):
        def __init__(self, name):
            casadi.Callback.__init__(self)
            self.construct(name, {"enable_fd": False})

        def get_n_in(self):
            return 1

        def get_n_out(self):
            return 1

        def get_sparsity_in(self, i):
            return casadi.Sparsity.dense(n, 1)

        def get_sparsity_out(self, i):
            return casadi.Sparsity.dense(m, 1)

        def eval(self, arg):
            f, g = values(np.asarray(arg[0], dtype=float).ravel())
            return [casadi.DM(np.concatenate([f, g]))]

        def has_jacobian(self):
            return True

        def get_jacobian(self, name, inames, onames, opts):
            self._jacobian = Jacobian(name)  # kept alive with its owner
            return self._jacobian

    return Values("vault_fg")


@dataclasses.dataclass(frozen=True)
class Solution:
    point: Point
    success: bool  # the solver's own verdict
    message: str
    solver_iterations: int | None  # the solver's count (SLSQP: None where the deadline stopped it)
    wall_s: float
    evaluations: int
    integrations: int
    jacobians: int
    # The iterate of lowest f within FEASIBLE_VIOLATION that the solve passed through,
    # where the last iterate is infeasible or higher in f (None otherwise): a solver can reach
    # an optimum without declaring it and walk away from it (IPOPT with a
    # limited-memory Hessian, until its iteration limit).
    best: Point | None = None


class BestIterate:
    """The feasible iterate of lowest f seen so far."""

    def __init__(self):
        self.point: Point | None = None

    def note(self, p: Point) -> None:
        if not p.failed and p.violation <= FEASIBLE_VIOLATION and (
                self.point is None or p.f < self.point.f):
            self.point = p

    def better_than(self, last: Point) -> Point | None:
        """The best iterate, where the last one is infeasible or higher in f."""
        best = self.point
        if best is None or best.z.tobytes() == last.z.tobytes():
            return None
        last_feasible = not last.failed and last.violation <= FEASIBLE_VIOLATION
        return None if last_feasible and best.f >= last.f else best
