"""The direct method with exact derivatives (`direct_derivatives = "exact"`).

The vault written out in CasADi: the TMT equations of `mjvault.reference.tmt` (thesis
eq. B.16) with the pole's force from cubic B-splines through the nodes of the pole
table (`mjvault.core.pole.poletable`), transcribed one RK4 step an interval, so that
CasADi differentiates every function of the problem exactly, twice, and IPOPT solves
it with its exact Hessian of the Lagrangian. A start (node-basis point) is solved in
stages:

1. a two-phase transcription (take-off to maximum bend, maximum bend to release, both
   times variables, the chord's rate zero at the first and no sample shorter, the chord
   at the release value at the second: every function of it is smooth), with the hand
   bound narrowing to `direct_relax_hand_Nm` at release (where set);
2. with `direct_tighten = "two-phase"`, the same with the job's own narrowing;
3. rounds on the simulator's own grid (its steps, the last one of variable length to the
   release; the max-bend time the parabola vertex of `constraints.max_bend_time`, the
   row of the smallest chord sample fixed in a round) until the release step and that
   row stop moving (or a round that left its start unmoved would go back to the grid
   before); from every dip of the chord within `BRANCH_M` of the smallest (the
   narrowing may start at either, a choice no gradient sees), the best answer kept;
4. where the highest feasible answer's height moves by 1 mm or more at a quarter step
   (an optimum of the 10 ms grid), accuracy rounds: grid rounds with the vault on the
   quarter step beside the grid's, the two heights within ACCURACY_M (`_Solves.accurate`).

Every answer is simulated again by the simulator and scored by the optimiser's own
constraints (`problem.score`): on the grid the transcription is the simulator's own
integration, so the two agree to ~1e-9 m. docs/notes/direct-method.md ("A transcription
with exact derivatives") measures the method; docs/MODEL.md states what it supports:
a torque-actuated vaulter with the thesis' hinge grip, without a hand power or take-off
energy bound (`supported`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import pathlib
import tempfile
import time

import numpy as np

from mjvault.core.pole import poletable
from mjvault.core.rk4 import rk4_step
from mjvault.core.sim import poleforce
from mjvault.core.vaulter.anthropometry import segments
from mjvault.core.vaulter.initial import initial_state
from mjvault.core.vaulter.kinematics import GRAVITY_MPS2
from mjvault.optimize import constraints, free, problem
from mjvault.optimize.basis import NodeBasis, chebyshev_nodes

# The B-splines' grid over (q, ν) = (sqrt(1 − c/L), μ/q): 200 × 201 nodes, ν to ±9.8.
SPLINE_NODES = (200, 201)
SPLINE_NU_MAX = 9.8
STAGE_ITERATIONS = 500  # IPOPT iterations of one stage, at most
TOLERANCE = 1e-8  # IPOPT's tol and constr_viol_tol
GRID_ROUNDS = 8  # grid rounds of one branch, at most
# Dips of the chord this close to the smallest start a branch of grid rounds each.
BRANCH_M = 1e-3
CONTROL_BOX = 2.0  # node torques over their bounds stay in ±this (the bounds are rows)
PHASE_MIN_STEPS = 5  # steps of a phase of the two-phase transcription, at least
RELEASE_MARGIN_M = 1e-6  # the chord stays this far below the release value before it
# Accuracy rounds (`_Solves.accurate`): where the highest feasible answer's height moves by
# problem.STEP_CHECK_HEIGHT_M or more at a quarter of the step (an optimum of the grid,
# owing its height to the step's error: docs/notes/direct-method.md, "Optima of the
# grid"), grid rounds with the same vault on the step check's quarter step beside it
# (FINE_DIVISIONS), the two heights within ACCURACY_M of each other, half the check's
# 1 mm. Half the step instead is 40 % cheaper but not enough: answers then had the
# half-step height within 0.2 mm and moved by 1.24 mm at a quarter step (the optimiser
# finds where both steps err alike).
FINE_DIVISIONS = 4
ACCURACY_M = 5e-4
# The fine vault's release lies in a window of this many equal steps (each at most the
# fine step) after its full fine steps, so that its release can move by a whole step of
# the grid's in a round, as the grid's does: with its last step alone variable (as the
# grid's), it moved by one fine step a round, and with half steps 16 rounds moved the
# release by 50 ms, the height still rising 30 mm a round (notes).
FINE_WINDOW = 2 * FINE_DIVISIONS
# Accuracy rounds start from the best answer where its height moves by less than this
# at a quarter step, else from the start (where it is feasible and converged): from
# answers 1.1 and 24 mm off they reached vaults 0.45 and 0.09 m above the rounds from the
# start; from one 640 mm off IPOPT ended infeasible after 500 iterations (notes; half
# steps beside the grid then).
ACCURACY_FROM_ANSWER_M = 0.05
# Accuracy rounds of a start, at most: off the benchmark their release step and bend row
# moved by one a round for eight rounds, the height still rising (notes).
ACCURACY_ROUNDS = 16
# In accuracy rounds the chord on the fine step, at its rows and between them (the
# cubic through its values and rates at two rows, at the middle), stays this far below
# its release value until APPROACH_S before the release: a vault whose chord rose to
# within a whisker of it and fell back, the release a hump later, is released at that
# first hump at a finer step (measured with half steps: 0.85 and 1.66 m lower at a
# quarter step, the hump 1 µm below the release value on half the step, at a row or
# between two). 1 mm of chord is 0.02 % of the pole, 25 × what a hump moved between half
# and quarter steps; in the last APPROACH_S the chord rises to its release value
# (~2 m/s, 40 mm).
TOUCH_MARGIN_M = 1e-3
APPROACH_S = 0.02
# A step's functions as C (`_compiled`): -O1 compiles the ~20 MB CasADi writes (the
# B-splines' coefficients, once per derivative) in ~30 s; -O2 takes far longer for
# little. No contraction into fused multiply-adds, as in the simulator's callback.
COMPILE_FLAGS = ("-O1", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math")
COMPILE_TIMEOUT_S = 900.0
# The direct phase's starts after their two-phase stages (`dropped`): one whose answer
# lies more than DROP_BELOW below the highest start's goes no further (the other
# worker's core then serves the starts that go on). The largest rise of a start's final
# answer over its two-phase answer measured is 5.2 % (seed 117: 6.776 to 7.129 m); the
# starts that ended on a low level after a top start's two-phase answer were 25-26 %
# below it there (seeds 131 and 146: 6.80 and 6.72 m against 9.10 m), and took 151 and
# 587 s where the top start took 64 and 105 (docs/notes/direct-method.md).
DROP_BELOW = 0.10
# A start whose two-phase answer is one a start before it reached (heights within
# SAME_HEIGHT of each other, relative; node coordinates, over their bounds, within
# SAME_COORDINATES) goes no further either: from there the two went through the same
# grid rounds to the same answer (notes).
SAME_HEIGHT = 1e-4
SAME_COORDINATES = 0.05
# IPOPT's filter takes no trial point whose constraint violation (its theta over the
# rows) exceeds THETA_MAX_FACT times that of the stage's start (or 1): at IPOPT's
# default of 1e4, seed 183's first grid round took a step to defects of 300 (a step's
# state far from the next node's), from where it ran 263 iterations, 584 s, of
# restoration to an infeasible answer; a trial point that far from the start's dynamics
# is not a step a Newton method recovers from, so the step is cut instead (seeds
# 181-200: every run at the optimum, the other runs' times unchanged; notes).
THETA_MAX_FACT = 10.0
# A grid round after the first starts from the multipliers of the round before (mapped
# step by step onto its grid, `Grid.warm`), with a small barrier: from the first
# untuned start this took the rounds after the first from 303 to 123 iterations, to the
# same answer (docs/notes/direct-method.md).
WARM_START = {"warm_start_init_point": "yes", "mu_init": 1e-4, "warm_start_bound_push": 1e-6,
              "warm_start_mult_bound_push": 1e-6}


def supported(job) -> str | None:
    """Why the exact transcription cannot solve this job, or None where it can."""
    sc, b = job.scenario, job.bounds
    if sc.actuators != "torque":
        return "needs a torque-actuated vaulter (scenario.actuators = \"torque\")"
    if sc.grip != "hinge":
        return "needs the thesis' hinge grip (scenario.grip = \"hinge\")"
    if sc.integrator != "RK4":
        return "needs the RK4 integrator (scenario.integrator = \"RK4\")"
    if b.hand_power_W is not None:
        return "has no hand power bound (bounds.hand_power_W = false)"
    if b.takeoff_energy_excess_J is not None:
        return "has no take-off energy bound (bounds.takeoff_energy_excess_J = false)"
    return None


# --- the model --------------------------------------------------------------------------


@functools.cache
def _splines():
    """B-splines over (q, ν) of p cos β (the force along the chord over B/L²) and the
    end tangents, through the pole table's values on a grid; nodes outside its valid
    cells are continued linearly from the last two valid ones (the constraints keep the
    iterates inside, where the table is valid). The table is of the normalised pole, so
    one set serves every scenario."""
    import casadi as ca

    tab = poletable.table()
    nq, nnu = SPLINE_NODES
    qg = np.linspace(math.sqrt(1 - poletable.C_OVER_L_MAX), math.sqrt(1 - 0.31), nq)
    nug = np.linspace(-SPLINE_NU_MAX, SPLINE_NU_MAX, nnu)
    q, nu = np.meshgrid(qg, nug, indexing="ij")
    out = tab.evaluate(1 - q**2, nu * q)
    fns = {}
    for name in ("p_chord", "base_tangent", "tip_tangent"):
        val = (np.cos(out["beta"]) * out["p"] if name == "p_chord" else out[name]).copy()
        for row in val:
            good = np.flatnonzero(np.isfinite(row))
            lo, hi = good[0], good[-1]
            for j in range(lo):
                row[j] = row[lo] + (row[lo + 1] - row[lo]) * (j - lo)
            for j in range(hi + 1, nnu):
                row[j] = row[hi] + (row[hi] - row[hi - 1]) * (j - hi)
        fns[name] = ca.interpolant(name, "bspline", [qg, nug], val.ravel(order="F"))
    return fns


EXTRAS = ("chord", "chord_rate", "p_chord", "base_t", "tip_t", "hand_z", "shoulder_z",
          "hip_z", "feet_z", "comx", "comz", "vcx", "vcz")
IEX = {k: i for i, k in enumerate(EXTRAS)}


# The model's numbers, inputs of its functions (so that one compiled function serves
# every scenario): the vaulter's and the pole's, then the job's limits; the controls add
# their own (`Poly6.layout`, `Free.layout`).
GEOMETRY = ("l1", "l2", "l3", "lt", "l5", "leg", "m1", "m2", "m3", "i1", "i2", "i3",
            "L", "B", "release")
LIMITS = ("hand", "hand_release", "shoulder_T", "hip_T", "shoulder_P", "hip_P",
          "shoulder_max", "shoulder_min", "hip_max", "hip_min", "shoulder_max_scale",
          "shoulder_min_scale", "hip_max_scale", "hip_min_scale")


class Params:
    """Named entries of one vector (numbers, or CasADi symbols)."""

    def __init__(self, layout, vector):
        offset = 0
        for name, size in layout:
            setattr(self, name, vector[offset] if size == 1 else vector[offset:offset + size])
            offset += size


@dataclasses.dataclass(frozen=True)
class Poly6:
    """The 21 poly6 coefficients through the node basis: a stage sees them all."""

    basis: NodeBasis

    @property
    def dim(self) -> int:
        return 21

    layout = (("scales", 3), ("vinv", 49))

    def values(self):
        vinv = np.linalg.inv(np.vander(chebyshev_nodes(self.basis.duration_s), 7))
        return {"scales": self.basis.scales_Nm, "vinv": vinv.ravel(order="F")}

    def torque(self, xs, t, prm):
        """(T1, T2, T3) at time t of the poly6 through the node-basis point xs."""
        import casadi as ca

        vinv = ca.reshape(prm.vinv, 7, 7)
        powers = ca.vertcat(*[t**k for k in range(6, -1, -1)]).T
        return ca.vertcat(*[powers @ vinv @ (xs[7 * i:7 * i + 7] * prm.scales[i])
                            for i in range(3)])

    stage_dim = dim
    at = torque

    def stage_columns(self, u, t0s):
        """The stages' control inputs for steps starting at t0s (u: all coordinates)."""
        import casadi as ca

        return ca.repmat(u, 1, len(t0s))

    def stage_value(self, u, t0):
        return u

    def used(self, t0s):
        """The coordinates steps starting at t0s depend on: all."""
        return np.arange(self.dim)

    def controls(self, u):
        return self.basis.to_torques(u)


@dataclasses.dataclass(frozen=True)
class Free:
    """Free controls (`mjvault.optimize.free.FreeSpace`): knot torques over their
    bounds, piecewise linear; a step sees the two knots about it (the knot spacing a
    whole number of steps, so that no step straddles a knot)."""

    space: free.FreeSpace

    @property
    def dim(self) -> int:
        return self.space.dim

    stage_dim = 7  # left knot (3), right knot (3), the left knot's time
    layout = (("scales", 3), ("knot_step", 1))

    def values(self):
        return {"scales": self.space.scales_Nm, "knot_step": self.space.step_s}

    def torque(self, xs, t, prm):
        import casadi as ca

        frac = (t - xs[6]) / prm.knot_step
        return ca.vertcat(*[prm.scales[j] * (xs[j] + frac * (xs[3 + j] - xs[j]))
                            for j in range(3)])

    def at(self, u, t, prm):
        """The torques at the knot time t (u: all coordinates)."""
        import casadi as ca

        i, k = round(t / self.space.step_s), self.space.knots
        return ca.vertcat(*[prm.scales[j] * u[j * k + i] for j in range(3)])

    def _knot(self, t0):
        i = math.floor(t0 / self.space.step_s + 1e-9)
        if i + 1 >= self.space.knots:
            raise ValueError(f"the free controls' {self.space.knots} knots end before "
                             f"{t0:.3f} s")
        return i

    def stage_columns(self, u, t0s):
        import casadi as ca

        k = self.space.knots
        cols = []
        for t0 in t0s:
            i = self._knot(t0)
            cols.append(ca.vertcat(u[i], u[k + i], u[2 * k + i], u[i + 1], u[k + i + 1],
                                   u[2 * k + i + 1], i * self.space.step_s))
        return ca.horzcat(*cols)

    def used(self, t0s):
        """The coordinates steps starting at t0s depend on: the knots about each."""
        k = self.space.knots
        i = np.unique([self._knot(t0) for t0 in t0s])
        return np.unique(np.concatenate([j * k + i + d for j in range(3) for d in (0, 1)]))

    def stage_value(self, u, t0):
        i, k = self._knot(t0), self.space.knots
        u = np.asarray(u, dtype=float)
        return np.r_[u[i], u[k + i], u[2 * k + i], u[i + 1], u[k + i + 1], u[2 * k + i + 1],
                     i * self.space.step_s]

    def controls(self, u):
        return self.space.controls(u)


class Model:
    """One job's vault in CasADi: f(y, τ) → ẏ, the extras at (y, τ) and one RK4 step
    of the controls (`Poly6` or `Free`); y = (qpos, qvel) as the simulator's."""

    def __init__(self, scenario, controls, bounds):
        import casadi as ca

        self.scenario, self.controls, self.bounds = scenario, controls, bounds
        self.dt = scenario.timestep_s
        self.release = scenario.release_chord_fraction * scenario.pole_length_m
        seg = segments(scenario.body_mass_kg, scenario.body_height_m)
        init = initial_state(scenario, seg)
        self.y0 = np.array(list(init.qpos) + list(init.qvel), dtype=float)
        layout = [(n, 1) for n in GEOMETRY + LIMITS] + list(controls.layout)
        values = _values(scenario, seg, bounds) | controls.values()
        self.p = np.concatenate([np.ravel(values[n]) for n, _ in layout]).astype(float)
        self.psym = ca.SX.sym("p", self.p.size)
        self.sym, self.val = Params(layout, self.psym), Params(layout, self.p)
        self.F, self.EX = _functions(self.sym, self.psym)
        self._stages = {}
        y, xs = ca.SX.sym("y", 10), ca.SX.sym("x", controls.stage_dim)
        t0, h = ca.SX.sym("t0"), ca.SX.sym("h")
        self.tq = ca.Function("tq", [xs, t0, self.psym], [controls.torque(xs, t0, self.sym)])
        self.step = ca.Function("step", [y, xs, t0, h, self.psym], [rk4_step(
            lambda t, yy: self.F(yy, controls.torque(xs, t, self.sym), self.psym), t0, y, h)])

    def stage(self, kind):
        """The function of one step of a transcription, and its rows' bounds (lo, hi):
        the step's defect and the path constraints at its end row, built once.

        "grid": inputs (y_prev, y, controls, t0, h, tb, T, chord at the bend row); the
        hand bound also narrowed from tb to the release. "shadow": inputs (y_prev, y,
        controls, t0, h); the defect, the chord at the row and between the two rows
        TOUCH_MARGIN_M below its release value only (the vault on the fine step beside
        a grid's, for its height). "two_phase": inputs (y_prev, y,
        controls, t0, h, tb, T, chord at tb, phase 2 or not, the release hand bound);
        the hand bound narrowed only in phase 2, the chord at its release value allowed
        at the last row."""
        if kind not in self._stages:
            fn, lo, hi = self._build_stage(kind)
            self._stages[kind] = (_compiled(fn), lo, hi)
        return self._stages[kind]

    def _build_stage(self, kind):
        import casadi as ca

        ctl, p = self.controls, self.psym
        yp, y, xs = ca.SX.sym("yp", 10), ca.SX.sym("y", 10), ca.SX.sym("x", ctl.stage_dim)
        t0, h, tbs, Ts, cbs = (ca.SX.sym(n) for n in ("t0", "h", "tb", "T", "cb"))
        t = t0 + h
        tau = ctl.torque(xs, t, self.sym)
        defects = [(e, 0, 0) for e in ca.vertsplit(y - self.step(yp, xs, t0, h, p))]
        consts = [ca.SX.sym("is2"), ca.SX.sym("hr")] if kind == "two_phase" else []
        rows = defects + self._rows(kind, yp, y, tau, t, h, tbs, Ts, cbs, *consts)
        inputs = {"shadow": [yp, y, xs, t0, h],
                  "grid": [yp, y, xs, t0, h, tbs, Ts, cbs]}.get(
                      kind, [yp, y, xs, t0, h, tbs, Ts, cbs, *consts])
        g, lo, hi = _stack(rows)
        return ca.Function(f"mjv_{kind}", [*inputs, p], [g]), lo, hi

    def _rows(self, kind, yp, y, tau, t, h, tbs, Ts, cbs, is2=None, hr=None):
        """A stage's rows after its defect (`stage`), of the torques tau at the step's end
        t."""
        P, p = self.sym, self.psym
        if kind == "shadow":
            ex0, ex1 = self.EX(yp, tau, p), self.EX(y, tau, p)  # chord and rate: no τ in them
            c0, c1 = ex0[IEX["chord"]], ex1[IEX["chord"]]
            middle = (c0 + c1) / 2 + h * (ex0[IEX["chord_rate"]] - ex1[IEX["chord_rate"]]) / 8
            return [(c1 - P.release, -np.inf, -TOUCH_MARGIN_M),
                    (middle - P.release, -np.inf, -TOUCH_MARGIN_M)]
        if kind == "grid":
            ex, path = self.path(y, tau, P.hand, symbolic=True)
            narrowed = P.hand + (t - tbs) / (Ts - tbs) * (P.hand_release - P.hand)
            return path + [
                (tau[0] / narrowed, -1, 1), (ex[IEX["chord"]] - cbs, 0, np.inf),
                (ex[IEX["chord"]] - P.release, -np.inf, -RELEASE_MARGIN_M)]
        ex, path = self.path(y, tau, P.hand + is2 * (t - tbs) / (Ts - tbs) * (hr - P.hand),
                             symbolic=True)
        return path + [(ex[IEX["chord"]] - cbs, 0, np.inf),
                       (ex[IEX["chord"]] - P.release, -np.inf, 0)]

    def block(self, kind):
        """The Hessian's pieces of a stage (`block_hessian`): functions (z, λ, c, p) →
        (the Hessian in z of λᵀ piece(z), its gradient) of its defect ("defect") and of
        its other rows (kind), each piece a function of a few numbers z a step (the
        defect of the state before, the torques at the step's three RK4 times and the
        step; the rows of the state, the torques and time at the step's end and the
        numbers of the narrowing; the fine vault's rows of the two states and the step);
        c: a step's constants (the two-phase's phase and release hand bound). Built and
        compiled once."""
        key = ("block", kind)
        if key not in self._stages:
            self._stages[key] = self._build_block(kind)
        return self._stages[key]

    def _build_block(self, kind):
        import casadi as ca

        p = self.psym
        yp, y = ca.SX.sym("yp", 10), ca.SX.sym("y", 10)
        tau = ca.SX.sym("tau", 9)
        h, t, tbs, Ts, cbs = (ca.SX.sym(n) for n in ("h", "t", "tb", "T", "cb"))
        consts = []
        if kind == "defect":  # (RK4 asks for the torques at t0, t0 + h/2 twice, t0 + h)
            torques = iter([tau[0:3], tau[3:6], tau[3:6], tau[6:9]])
            out = -rk4_step(lambda _t, yy: self.F(yy, next(torques), p), 0.0, yp, h)
            z = ca.vertcat(yp, tau, h)
        elif kind == "shadow":
            out = _stack(self._rows(kind, yp, y, ca.SX.zeros(3), None, h, None, None, None))[0]
            z = ca.vertcat(yp, y, h)
        else:
            tc = ca.SX.sym("tc", 3)
            consts = [ca.SX.sym("is2"), ca.SX.sym("hr")] if kind == "two_phase" else []
            out = _stack(self._rows(kind, None, y, tc, t, None, tbs, Ts, cbs, *consts))[0]
            z = ca.vertcat(y, tc, t, tbs, Ts, cbs)
        cs = ca.vertcat(*consts) if consts else ca.SX(0, 1)
        fn = _compiled(ca.Function(f"mjv_block_{kind}", [z, cs, p], [out]))
        Z = ca.MX.sym("z", z.shape[0])
        lam = ca.MX.sym("lam", out.shape[0])
        c = ca.MX.sym("c", len(consts))
        P = ca.MX.sym("p", p.shape[0])
        H, grad = ca.hessian(ca.dot(lam, fn(Z, c, P)), Z)
        return ca.Function(f"hess_{kind}", [Z, lam, c, P], [H, grad])

    def advance(self, y, u, t0, h):
        """One step of the numeric state y under all coordinates u."""
        return np.array(self.step(y, self.controls.stage_value(u, t0), t0, h, self.p)).ravel()

    @property
    def controls_rows(self) -> int:
        """Rows of `path` on the torques and powers (the first ones)."""
        b = self.bounds
        return 3 + (b.shoulder_power_W is not None) + (b.hip_power_W is not None)

    def path(self, y, tau, hand_bound, *, symbolic=False):
        """The job's path constraints at one row as (expression, lo, hi), the torque and
        power rows first (their count: `controls_rows`), and the extras there; in the
        model's numbers as symbols (a stage's function) or as values."""
        b = self.bounds
        P, p = (self.sym, self.psym) if symbolic else (self.val, self.p)
        ex = self.EX(y, tau, p)
        rows = [(tau[0] / hand_bound, -1, 1), (tau[1] / P.shoulder_T, -1, 1),
                (tau[2] / P.hip_T, -1, 1)]
        if b.shoulder_power_W is not None:
            rows.append((tau[1] * y[8] / P.shoulder_P, -1, 1))
        if b.hip_power_W is not None:
            rows.append((tau[2] * y[9] / P.hip_P, -1, 1))
        rows += [((y[3] - P.shoulder_max) / P.shoulder_max_scale, -np.inf, 0),
                 ((P.shoulder_min - y[3]) / P.shoulder_min_scale, -np.inf, 0),
                 ((y[4] - P.hip_max) / P.hip_max_scale, -np.inf, 0),
                 ((P.hip_min - y[4]) / P.hip_min_scale, -np.inf, 0)]
        rows += [(ex[IEX[k]], 0, np.inf) for k in ("hand_z", "shoulder_z", "hip_z", "feet_z",
                                                   "base_t", "tip_t", "p_chord")]
        return ex, rows

    def terminal(self, ex):
        """The objective (the ballistic peak of the COM from the release row) and the
        release conditions: the chord at its release value, rising, the apex over the
        bar window."""
        b = self.bounds
        vz = ex[IEX["vcz"]]
        apex = ex[IEX["comx"]] + ex[IEX["vcx"]] * vz / GRAVITY_MPS2
        rows = [(ex[IEX["chord"]] - self.release, 0, 0), (vz, 0, np.inf),
                (apex, b.bar_x_min_m, b.bar_x_max_m)]
        return ex[IEX["comz"]] + vz * vz / (2 * GRAVITY_MPS2), rows

    def extras(self, y):
        import casadi as ca

        return self.EX(y, ca.DM.zeros(3), self.p)


def _values(sc, seg, b) -> dict:
    """The numbers of GEOMETRY and LIMITS for a scenario, its segments and bounds (an
    absent power bound has no rows; its entry is a placeholder)."""
    sc_ = constraints._scale
    return {
        "l1": seg.l1_m, "l2": seg.l2_m, "l3": seg.l3_m, "lt": seg.trunk_length_m,
        "l5": seg.l5_m, "leg": seg.leg_length_m, "m1": seg.masses_kg[0],
        "m2": seg.masses_kg[1], "m3": seg.masses_kg[2], "i1": seg.inertias_kgm2[0],
        "i2": seg.inertias_kgm2[1], "i3": seg.inertias_kgm2[2], "L": sc.pole_length_m,
        "B": sc.pole_stiffness_Nm2, "release": sc.release_chord_fraction * sc.pole_length_m,
        "hand": b.hand_torque_Nm, "hand_release": b.hand_torque_release_Nm,
        "shoulder_T": b.shoulder_torque_Nm, "hip_T": b.hip_torque_Nm,
        "shoulder_P": b.shoulder_power_W or 1.0, "hip_P": b.hip_power_W or 1.0,
        "shoulder_max": b.shoulder_max_rad, "shoulder_min": b.shoulder_min_rad,
        "hip_max": b.hip_max_rad, "hip_min": b.hip_min_rad,
        "shoulder_max_scale": sc_(b.shoulder_max_rad),
        "shoulder_min_scale": sc_(b.shoulder_min_rad),
        "hip_max_scale": sc_(b.hip_max_rad), "hip_min_scale": sc_(b.hip_min_rad)}


def _functions(P, p):
    """f(y, τ, p) → ẏ (TMT, eq. B.16) and the extras at (y, τ, p), as SX Functions of
    the model's numbers p (named by P)."""
    import casadi as ca

    spl = _splines()
    L, B, G = P.L, P.B, GRAVITY_MPS2
    y = ca.SX.sym("y", 10)
    tau = ca.SX.sym("tau", 3)
    x, z, phi, th, ps = (y[i] for i in range(5))
    v = y[5:]
    a1, a2 = phi, phi - th
    a3 = a2 - ps
    s1, c1, s2, c2, s3, c3 = (ca.sin(a1), ca.cos(a1), ca.sin(a2), ca.cos(a2), ca.sin(a3),
                              ca.cos(a3))
    l1, l2, l3, lt, l5 = P.l1, P.l2, P.l3, P.lt, P.l5
    rows = [
        [1, 0, 0, 0, 0], [0, 1, 0, 0, 0], [0, 0, 1, 0, 0],
        [1, 0, -l2 * c1 - l3 * c2, l3 * c2, 0], [0, 1, l2 * s1 + l3 * s2, -l3 * s2, 0],
        [0, 0, 1, -1, 0],
        [1, 0, -l2 * c1 - lt * c2 - l5 * c3, lt * c2 + l5 * c3, l5 * c3],
        [0, 1, l2 * s1 + lt * s2 + l5 * s3, -lt * s2 - l5 * s3, -l5 * s3],
        [0, 0, 1, -1, -1]]
    T = ca.SX.zeros(9, 5)
    for i in range(9):
        for j in range(5):
            T[i, j] = rows[i][j]
    w1 = v[2]
    w2 = w1 - v[3]
    w3 = w2 - v[4]
    arm, trunk, legs = l2 * w1 * w1, w2 * w2, l5 * w3 * w3
    h = ca.vertcat(0, 0, 0, arm * s1 + l3 * trunk * s2, arm * c1 + l3 * trunk * c2, 0,
                   arm * s1 + lt * trunk * s2 + legs * s3,
                   arm * c1 + lt * trunk * c2 + legs * c3, 0)
    m1, m2, m3 = P.m1, P.m2, P.m3
    M = ca.vertcat(m1, m1, P.i1, m2, m2, P.i2, m3, m3, P.i3)
    hx, hz = x + l1 * s1, z + l1 * c1
    chord = ca.sqrt(hx * hx + hz * hz)
    ux, uz = hx / chord, hz / chord
    c = chord / L
    mu = tau[0] * L / B
    qn = ca.vertcat(ca.sqrt(1 - c), mu / ca.sqrt(1 - c))
    p_chord = spl["p_chord"](qn)
    p_normal = mu / c  # exact: the force has no moment about the base
    fx = B / L**2 * (p_chord * ux - p_normal * uz)
    fz = B / L**2 * (p_chord * uz + p_normal * ux)
    t1, t2, t3 = tau[0], tau[1], tau[2]
    f = ca.vertcat(fx, fz - m1 * G, l1 * c1 * fx - l1 * s1 * fz + t1 + t2, 0, -m2 * G,
                   t3 - t2, 0, -m3 * G, -t3)
    qacc = ca.solve(T.T @ ca.diag(M) @ T, T.T @ (f - M * h))
    shoulder_z = z - l2 * c1
    hip_z = shoulder_z - lt * c2
    mt = m1 + m2 + m3
    rate = T @ v
    extras = ca.vertcat(
        chord, (hx * (v[0] + l1 * c1 * w1) + hz * (v[1] - l1 * s1 * w1)) / chord, p_chord,
        spl["base_tangent"](qn), spl["tip_tangent"](qn), hz, shoulder_z, hip_z,
        hip_z - P.leg * c3,
        (m1 * x + m2 * (x - l2 * s1 - l3 * s2) + m3 * (x - l2 * s1 - lt * s2 - l5 * s3)) / mt,
        (m1 * z + m2 * (z - l2 * c1 - l3 * c2) + m3 * (z - l2 * c1 - lt * c2 - l5 * c3)) / mt,
        (m1 * rate[0] + m2 * rate[3] + m3 * rate[6]) / mt,
        (m1 * rate[1] + m2 * rate[4] + m3 * rate[7]) / mt)
    return (ca.Function("f", [y, tau, p], [ca.vertcat(v, qacc)]),
            ca.Function("ex", [y, tau, p], [extras]))


@functools.lru_cache(maxsize=4)
def model(scenario, controls, bounds) -> Model:
    """The Model of a job's scenario and bounds in these controls (`Poly6` of the
    job's node basis, or `Free`), built once per process."""
    return Model(scenario, controls, bounds)


def _stack(rows):
    import casadi as ca

    return (ca.vertcat(*[r[0] for r in rows]), np.array([r[1] for r in rows], dtype=float),
            np.array([r[2] for r in rows], dtype=float))


# --- transcriptions ---------------------------------------------------------------------


class TwoPhase:
    """Phase 1 of n1 equal steps to the max bend tb, phase 2 of n2 to the release T; the
    hand bound narrows from tb to `hand_release_Nm` at T."""

    BEND, BELOW_RELEASE = -2, -1  # rows of a stage, from its end
    fixed = np.zeros(0, dtype=int)  # (poly6: every step sees every coordinate; `Grid.fixed`)

    def __init__(self, m: Model, n1: int, n2: int, hand_release_Nm: float, threads: int = 1):
        import casadi as ca

        if not isinstance(m.controls, Poly6):
            raise TypeError("the two-phase transcription is of poly6 controls")
        hand = m.bounds.hand_torque_Nm
        stage, lo, hi = m.stage("two_phase")

        N = n1 + n2
        xn, tb, T, Ys = ca.MX.sym("x", 21), ca.MX.sym("tb"), ca.MX.sym("T"), ca.MX.sym("Y", 10, N)
        self.w = ca.vertcat(xn, tb, T, ca.vec(Ys))
        h1, h2 = tb / n1, (T - tb) / n2
        t0s = ca.horzcat(ca.DM(np.arange(n1)).T * h1, tb + ca.DM(np.arange(n2)).T * h2)
        hs = ca.horzcat(ca.repmat(h1, 1, n1), ca.repmat(h2, 1, n2))
        ex_b = m.extras(Ys[:, n1 - 1])
        is2 = ca.DM(np.r_[np.zeros(n1), np.ones(n2)]).T
        out = shooting(stage, m.y0, Ys, ca.repmat(xn, 1, N), t0s, hs,
                       [tb, T, ex_b[IEX["chord"]], is2, hand_release_Nm, ca.DM(m.p)], threads)
        self.blocks = [Block("two_phase", m.y0, Ys, ca.repmat(xn, 1, N), t0s, hs,
                             (tb, T, ex_b[IEX["chord"]]),
                             ca.vertcat(is2, ca.DM(np.full((1, N), hand_release_Nm))))]
        k = out.shape[0]
        LO, HI = np.tile(lo[:, None], (1, N)), np.tile(hi[:, None], (1, N))
        LO[k + self.BEND, n1 - 1] = -np.inf  # the bend row against itself
        HI[k + self.BELOW_RELEASE, N - 1] = np.inf  # the release row: a terminal equality
        _, path0 = m.path(ca.DM(m.y0), m.controls.at(xn, 0.0, m.val), hand)
        height, term = m.terminal(m.extras(Ys[:, N - 1]))
        g, lbg, ubg = _stack(path0[:m.controls_rows] + [(ex_b[IEX["chord_rate"]], 0, 0)] + term
                             + [(T - tb, 0.1, np.inf)])
        self.g = ca.vertcat(ca.vec(out), g)
        self.tail = g  # (the rows after the steps, `block_hessian`)
        self.lbg = np.r_[LO.ravel(order="F"), lbg]
        self.ubg = np.r_[HI.ravel(order="F"), ubg]
        self.f = -height
        self.lbw = np.r_[np.full(21, -CONTROL_BOX), 0.2, 0.5, np.full(10 * N, -np.inf)]
        self.ubw = np.r_[np.full(21, CONTROL_BOX), 1.0, 1.5, np.full(10 * N, np.inf)]
        self.m, self.n1, self.n2, self.k, self.N = m, n1, n2, k, N
        self.threads = threads

    def guess(self, xnodes, tb, T):
        ys, y = [], self.m.y0
        for k in range(self.n1 + self.n2):
            t0, h = (k * tb / self.n1, tb / self.n1) if k < self.n1 else \
                (tb + (k - self.n1) * (T - tb) / self.n2, (T - tb) / self.n2)
            y = self.m.advance(y, xnodes, t0, h)
            ys.append(y)
        return np.concatenate([xnodes, [tb, T], np.ravel(ys)])

    @staticmethod
    def times(w):
        return float(w[21]), float(w[22])


class Grid:
    """n full steps of the simulator's and the release step; ib: the row of the smallest
    chord sample, about which the max-bend time is the parabola vertex.

    fine: with a number nf, the same controls' vault on the fine step (the step over
    FINE_DIVISIONS) beside it (nf full fine steps and a window of FINE_WINDOW equal
    ones to its own release, its states and release time variables
    after the grid's), its height within ACCURACY_M of the grid's (`_Solves.accurate`).
    pull: (R, ε), rows |R u| ≤ ε on the control coordinates u, after all others
    (`solve_pulled`).
    """

    NARROWED, BEND, BELOW_RELEASE = -3, -2, -1  # rows of a stage, from its end

    def __init__(self, m: Model, n: int, ib: int, threads: int = 1, fine: int | None = None,
                 pull=None):
        import casadi as ca

        b, dt, ctl = m.bounds, m.dt, m.controls
        nc = self.nc = ctl.dim
        stage, lo, hi = m.stage("grid")

        N = n + 1
        xn, T, Ys = ca.MX.sym("x", nc), ca.MX.sym("T"), ca.MX.sym("Y", 10, N)
        self.w = ca.vertcat(xn, T, ca.vec(Ys))

        def chord(col):
            return m.extras(Ys[:, col])[IEX["chord"]]

        c0, c1, c2 = chord(ib - 2), chord(ib - 1), chord(ib)  # rows ib − 1, ib, ib + 1
        a = ((c2 - c1) / dt + (c0 - c1) / dt) / (2 * dt)
        bb = -(c0 - c1) / dt + a * dt
        tb = ib * dt - bb / (2 * a)
        t0s = np.arange(N) * dt
        columns, hs = ctl.stage_columns(xn, t0s), release_steps(n, dt, T)
        out = shooting(stage, m.y0, Ys, columns, ca.DM(t0s).T, hs, [tb, T, c1, ca.DM(m.p)],
                       threads)
        self.blocks = [Block("grid", m.y0, Ys, columns, ca.DM(t0s).T, hs, (tb, T, c1))]
        k = out.shape[0]
        LO, HI = np.tile(lo[:, None], (1, N)), np.tile(hi[:, None], (1, N))
        LO[k + self.NARROWED, :ib - 1], HI[k + self.NARROWED, :ib - 1] = -np.inf, np.inf
        LO[k + self.BEND, ib - 1] = -np.inf
        HI[k + self.BELOW_RELEASE, N - 1] = np.inf
        _, path0 = m.path(ca.DM(m.y0), ctl.at(xn, 0.0, m.val), b.hand_torque_Nm)
        height, term = m.terminal(m.extras(Ys[:, N - 1]))
        tail = path0[:m.controls_rows] + term + [(a, 1e-6, np.inf)]
        self.tail_rows = len(tail)  # (a fine vault's two rows and the pull's after them)
        T_lo, T_hi = release_bounds(n, dt)
        self.lbw = np.r_[np.full(nc, -CONTROL_BOX), T_lo, np.full(10 * N, -np.inf)]
        self.ubw = np.r_[np.full(nc, CONTROL_BOX), T_hi, np.full(10 * N, np.inf)]
        steps, LO, HI = [ca.vec(out)], [LO.ravel(order="F")], [HI.ravel(order="F")]
        self.fine = fine
        if fine is not None:
            hf, K = dt / FINE_DIVISIONS, FINE_WINDOW
            Nf = fine + K
            shadow, slo, shi = m.stage("shadow")
            Tf, Yf = ca.MX.sym("Tf"), ca.MX.sym("Yf", 10, Nf)
            self.w = ca.vertcat(self.w, Tf, ca.vec(Yf))
            hw = (Tf - fine * hf) / K  # the window's steps
            t0f = ca.horzcat(ca.DM(np.arange(fine) * hf).T,
                             fine * hf + hw * ca.DM(np.arange(K)).T)
            # (free controls' knots chosen at the window's nominal times: it may straddle
            # one, the torque there then continued from the knots before; the fine vault
            # is a reference for the height, the simulator has the last word)
            nominal = np.arange(Nf) * hf
            columns_f = ctl.stage_columns(xn, nominal)
            hsf = ca.horzcat(ca.DM(np.full(fine, hf)).T, ca.repmat(hw, 1, K))
            outf = shooting(shadow, m.y0, Yf, columns_f, t0f, hsf, [ca.DM(m.p)], threads)
            self.blocks.append(Block("shadow", m.y0, Yf, columns_f, t0f, hsf, ()))
            self.Nf, self.kf = Nf, outf.shape[0]
            LOf, HIf = np.tile(slo[:, None], (1, Nf)), np.tile(shi[:, None], (1, Nf))
            approach = min(Nf - 1, round(APPROACH_S / hf))
            HIf[-2:, Nf - 1 - approach:Nf - 1] = -RELEASE_MARGIN_M
            HIf[-2:, Nf - 1] = np.inf  # its release row: a terminal equality
            steps.append(ca.vec(outf))
            LO.append(LOf.ravel(order="F"))
            HI.append(HIf.ravel(order="F"))
            height_f, term_f = m.terminal(m.extras(Yf[:, Nf - 1]))
            tail += [term_f[0], (height - height_f, -ACCURACY_M, ACCURACY_M)]
            self.tail_rows_fine = 2
            self.lbw = np.r_[self.lbw, fine * hf + 1e-5, np.full(10 * Nf, -np.inf)]
            self.ubw = np.r_[self.ubw, (fine + K) * hf, np.full(10 * Nf, np.inf)]
        if pull is not None:  # (rows R, ε): |R u| ≤ ε, the continuation of `solve_pulled`
            rows, eps = pull
            ru = ca.mtimes(ca.DM(rows), xn)
            tail += [(ru[i], -eps, eps) for i in range(rows.shape[0])]
        g, lbg, ubg = _stack(tail)
        self.g = ca.vertcat(*steps, g)
        self.tail = g  # (the rows after the steps, `block_hessian`)
        self.lbg = np.r_[tuple(LO) + (lbg,)]
        self.ubg = np.r_[tuple(HI) + (ubg,)]
        self.f = -height
        self.m, self.n, self.ib, self.k, self.N = m, n, ib, k, N
        self.threads = threads
        # Coordinates no step depends on (free knots after the release step): fixed at
        # their start (IPOPT then leaves them out), so that knots kept for later rounds
        # change nothing IPOPT sees, not even its barrier's average.
        used = [ctl.used(t0s)] + ([] if fine is None else [ctl.used(nominal)])
        self.fixed = np.setdiff1d(np.arange(nc), np.concatenate(used))

    def guess(self, u, T, Tf=None):
        """The point of the vault of coordinates u released at T (with `fine`, released
        at Tf on the fine step)."""
        dt, nc = self.m.dt, self.nc
        parts = [u]
        for n, h, release, at, last in ((self.n, dt, T, nc, 1),
                                        (self.fine, dt / FINE_DIVISIONS, Tf,
                                         nc + 1 + 10 * self.N, FINE_WINDOW)):
            if n is None:
                break
            release = min(max(release, self.lbw[at]), self.ubw[at])
            ys, y = [], self.m.y0
            hl = (release - n * h) / last
            for k in range(n + last):
                y = self.m.advance(y, u, k * h if k < n else n * h + (k - n) * hl,
                                   h if k < n else hl)
                ys.append(y)
            parts += [[release], np.ravel(ys)]
        return np.concatenate(parts)

    def warm(self, before, rec):
        """The multipliers of the answer `rec` of the round `before` (a Grid of the same
        model, with a vault on the fine step where this has one, or without one) on this
        grid: step j's rows from step j there, the release step's from the release step,
        a step more repeating the one before the release, the rows after the steps as
        they were; the states' bounds have none; a fine vault's rows none where `before`
        has no fine vault."""
        if before.fine is not None and self.fine is None:
            raise ValueError("a grid warm-starts from a grid with the same vaults or fewer")

        def steps(old, N):
            if N <= old.shape[0]:
                return np.r_[old[:N - 1], old[-1:]].ravel()
            return np.r_[old[:-1], np.repeat(old[-2:-1], N - old.shape[0], axis=0),
                         old[-1:]].ravel()

        lg, lx = rec["lam_g"], rec["lam_x"]
        main = before.N * before.k
        parts = [steps(lg[:main].reshape(before.N, before.k), self.N)]
        xs = [lx[:self.nc + 1], np.zeros(10 * self.N)]
        tail = lg[main:]
        if self.fine is not None and before.fine is None:  # the fine vault's rows: none
            parts.append(np.zeros(self.Nf * self.kf))
            xs += [np.zeros(1 + 10 * self.Nf)]
            tail = np.r_[tail[:before.tail_rows], np.zeros(self.tail_rows_fine),
                         tail[before.tail_rows:]]
        elif self.fine is not None:
            shadow = before.Nf * before.kf
            parts.append(steps(lg[main:main + shadow].reshape(before.Nf, before.kf), self.Nf))
            tail = lg[main + shadow:]
            at = before.nc + 1 + 10 * before.N
            xs += [lx[at:at + 1], np.zeros(10 * self.Nf)]
        return np.r_[tuple(parts) + (tail,)], np.r_[tuple(xs)]

    def split(self, w):
        """(control coordinates, release time) of a point."""
        return w[:self.nc], float(w[self.nc])

    def moves(self, w, g):
        """(release step, whether the bend row's neighbours touch it) of an answer."""
        nc = self.nc
        T = float(w[nc])
        n = self.n + int(T > self.ubw[nc] - 1e-6) - int(T < self.lbw[nc] + 1e-6)
        bend = g[:self.k * (self.n + 1)].reshape(self.n + 1, self.k)[:, self.k + self.BEND]
        touching = bool(min(bend[self.ib - 2], bend[self.ib]) < 1e-7)
        return n, touching

    def bend_row(self, w):
        """The row of the smallest chord of the grid's vault at the point w (its own
        states: at a converged answer the simulator's)."""
        ys = np.reshape(w[self.nc + 1:self.nc + 1 + 10 * self.N], (self.N, 10))
        chord = [float(self.m.extras(y)[IEX["chord"]]) for y in np.r_[[self.m.y0], ys]]
        return int(np.argmin(chord))

    def fine_moves(self, w):
        """(the release time on the fine step, its full fine steps next: a whole step of
        the grid's later or earlier where it is at its window's end) of an answer."""
        at = self.nc + 1 + 10 * self.N
        Tf = float(w[at])
        move = int(Tf > self.ubw[at] - 1e-6) - int(Tf < self.lbw[at] + 1e-6)
        return Tf, max(0, self.fine + FINE_DIVISIONS * move)


@dataclasses.dataclass(frozen=True)
class Block:
    """The steps of one stage in a transcription (`block_hessian`): its kind (a
    `Model.stage`), the state before the first, the states Ys (10 × N), the control
    columns and the steps' start times and lengths (1 × N), the narrowing's numbers
    (tb, T, chord at the bend row; none for the fine vault) and the two-phase's
    constants (phase, release hand bound; 2 × N)."""

    kind: str
    y0: np.ndarray
    ys: object
    columns: object
    t0s: object
    hs: object
    narrowing: tuple
    consts: object = None


def block_hessian(pb, threads: int = 1):
    """The Hessian of the Lagrangian σ f + λᵀ g of a transcription pb as IPOPT's
    `hess_lag` (as `hessian`), summed from its steps' pieces: each step's rows are
    functions of a few numbers z (`Model.block`: 20 for the defect, 17 for the path
    rows, 21 for the fine vault's), whose dense Hessians H_k (one forward-over-reverse
    product of the piece per number) give Σ J_kᵀ H_k J_k, J_k = ∂z_k/∂w; to that the
    Hessian, by `coloured_hessian`, of σ f + λᵀ over the rows after the steps + μᵀ z(w)
    over the numbers z not linear in w (the torques of the steps whose time or length
    is a variable; the narrowing's max-bend time and chord at the bend row), μ their
    gradients in the pieces. Where `hessian` colours the whole graph (61 products of
    each step on a grid), this takes 20 of the defect, 17 of the cheaper path rows and
    a colouring of a graph without the steps: 4× faster on a grid (notes)."""
    import casadi as ca

    m = pb.m
    w = pb.w
    nw = w.shape[0]
    sigma, lam, p0 = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", pb.g.shape[0]), ca.MX.sym("p", 0)
    P = ca.DM(m.p)
    H1 = ca.MX(nw, nw)
    curved, mus, grads = [], [], []  # μᵀ z(w) over the numbers z not linear in w

    def add(expr, grad):
        curved.append(expr)
        mus.append(ca.MX.sym(f"mu{len(mus)}", expr.numel()))
        grads.append(ca.vec(grad))

    off = 0
    for blk in pb.blocks:
        N = blk.ys.shape[1]
        k = m.stage(blk.kind)[1].size
        L = ca.reshape(lam[off:off + k * N], k, N)
        off += k * N
        yprev = ca.horzcat(ca.DM(blk.y0), blk.ys[:, :-1])
        t0s, hs = blk.t0s, blk.hs
        taus = [_map(m.tq, N, threads)(blk.columns, t0s + f * hs, P) for f in (0.0, 0.5, 1.0)]
        parts = [("defect", ca.vertcat(yprev, *taus, hs), L[:10, :], ca.DM(0, N))]
        if blk.kind == "shadow":
            parts.append(("shadow", ca.vertcat(yprev, blk.ys, hs), L[10:, :], ca.DM(0, N)))
        else:
            tb, T, cb = (ca.repmat(v, 1, N) for v in blk.narrowing)
            consts = blk.consts if blk.consts is not None else ca.DM(0, N)
            parts.append((blk.kind, ca.vertcat(blk.ys, taus[2], t0s + hs, tb, T, cb),
                          L[10:, :], consts))
        G = []
        for kind, Z, Lk, C in parts:
            nz = Z.shape[0]
            Hk, Gk = _map(m.block(kind), N, threads)(Z, Lk, C, P)
            J = ca.jacobian(ca.vec(Z), w)
            H1 += ca.mtimes(J.T, ca.mtimes(ca.diagcat(*ca.horzsplit(Hk, nz)), J))
            G.append(Gk)
        # the steps whose time or length is a variable: their torques are not linear in w
        sp = ca.jacobian_sparsity(ca.vec(ca.vertcat(t0s, hs)), w)
        var = sorted({int(r) // 2 for r in sp.get_triplet()[0]})
        if var:
            tv = [m.tq(blk.columns[:, j], t0s[j] + f * hs[j], P) for j in var
                  for f in (0.0, 0.5, 1.0)]
            g_tau = G[0][10:19, var]
            if blk.kind != "shadow":  # (the torques at the step's end: the path rows' too)
                g_tau = ca.vertcat(g_tau[:6, :], g_tau[6:9, :] + G[1][10:13, var])
            add(ca.vertcat(*tv), ca.vertcat(*[g_tau[3 * f:3 * f + 3, i] for i in range(len(var))
                                              for f in range(3)]))
        if blk.kind != "shadow":  # the max-bend time and the chord at the bend row
            add(ca.vertcat(blk.narrowing[0], blk.narrowing[2]),
                ca.vertcat(ca.sum2(G[1][14, :]), ca.sum2(G[1][16, :])))
    lt = ca.MX.sym("lam_tail", pb.g.shape[0] - off)
    rest = sigma * pb.f + ca.dot(lt, pb.tail) + sum(ca.dot(mu, z) for mu, z in zip(mus, curved))
    h2 = coloured_hessian(rest, w, [sigma, lt, *mus])
    hess = ca.triu(H1) + h2(w, sigma, lam[off:], *grads)
    return ca.Function("nlp_hess_l", [w, p0, sigma, lam], [hess],
                       ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])


def _compiled(fn):
    """fn as C: fn and its first forward, first reverse and forward-over-reverse
    derivatives (what IPOPT's Jacobian and exact Hessian ask of a step) generated by
    CasADi, compiled once per machine into the simulator's cache and loaded as a CasADi
    external; fn itself (CasADi's virtual machine, the same operations) where no
    compiler is found, or with `MJVAULT_COMPILED=0` or `MJVAULT_EXACT_COMPILED=0` (the
    latter leaves the simulator's callback compiled). The model's numbers are inputs,
    so one library serves every scenario."""
    import casadi as ca

    if os.environ.get("MJVAULT_EXACT_COMPILED", "1") == "0":
        return fn
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(f"{fn.name()}.c", {"with_header": False})
        for f in (fn, fn.forward(1), fn.reverse(1), fn.reverse(1).forward(1)):
            cg.add(f)
        cg.generate(tmp + os.sep)
        path = poleforce.compiled_path(pathlib.Path(tmp) / f"{fn.name()}.c",
                                       flags=COMPILE_FLAGS, timeout_s=COMPILE_TIMEOUT_S)
    return fn if path is None else ca.external(fn.name(), str(path))


def _map(stage, n, threads):
    return stage.map(n, "thread", threads) if threads > 1 else stage.map(n, "serial")


def shooting(stage, y0, Ys, columns, t0s, hs, inputs, threads=1):
    """A multiple-shooting transcription's steps: the stage (inputs y_prev, y, controls,
    t0, h, then `inputs`) at each column of the states Ys, from the column before (y0
    before the first) over a step of hs from t0s, its defect y − step(y_prev) and rows
    stacked column by column."""
    import casadi as ca

    yprev = ca.horzcat(ca.DM(y0), Ys[:, :-1])
    return _map(stage, Ys.shape[1], threads)(yprev, Ys, columns, t0s, hs, *inputs)


def release_steps(n, dt, T):
    """The steps to a release at T: n of dt, then one of T − n dt (`release_bounds`)."""
    import casadi as ca

    return ca.horzcat(ca.DM(np.full(n, dt)).T, T - n * dt)


def release_bounds(n, dt):
    """The bounds of the release time after n full steps: the last step between 1e-5 s
    and a whole step."""
    return n * dt + 1e-5, (n + 1) * dt


def ipopt_options(max_iter, warm=False):
    """IPOPT's options of every solve of the exact method (warm: from multipliers)."""
    opts = {"ipopt.max_iter": max(int(max_iter), 0), "ipopt.print_level": 0,
            "print_time": False, "ipopt.tol": TOLERANCE, "ipopt.constr_viol_tol": TOLERANCE,
            "ipopt.sb": "yes", "show_eval_warnings": False,
            "ipopt.theta_max_fact": THETA_MAX_FACT}
    if warm:
        opts.update({f"ipopt.{k}": v for k, v in WARM_START.items()})
    return opts


# --- solving ----------------------------------------------------------------------------


def _ticker(nx, ng, on_iteration, deadline):
    """An IPOPT iteration callback: counts iterations, stops the solve past `deadline`
    (perf_counter s, or None)."""
    import casadi as ca

    class Tick(ca.Callback):
        def __init__(self):
            ca.Callback.__init__(self)
            self.construct("tick", {})

        def get_n_in(self):
            return ca.nlpsol_n_out()

        def get_n_out(self):
            return 1

        def get_name_in(self, i):
            return ca.nlpsol_out(i)

        def get_name_out(self, i):
            return "ret"

        def get_sparsity_in(self, i):
            name = ca.nlpsol_out(i)
            if name == "f":
                return ca.Sparsity.scalar()
            if name in ("x", "lam_x"):
                return ca.Sparsity.dense(nx)
            if name in ("g", "lam_g"):
                return ca.Sparsity.dense(ng)
            return ca.Sparsity(0, 0)

        def eval(self, arg):
            if on_iteration is not None:
                on_iteration(1)
            return [1 if deadline is not None and time.perf_counter() > deadline else 0]

    return Tick()


def hessian(w, f, g):
    """The Hessian of the Lagrangian σ f + λᵀ g in w as IPOPT's `hess_lag` (inputs x, p,
    σ, λ; its upper triangle), from `coloured_hessian`. What CasADi builds itself with
    its own colouring (`Sparsity.star_coloring`), which takes 2 s on a grid and 21 s on
    an accuracy round's (the rows of the control coordinates, which every step sees, are
    dense): `star_coloring2` gives the same number of colours in 0.02–0.3 s (the
    pattern, propagated through the graph, 0.04 and 1.4 s). A transcription's own is
    `block_hessian`."""
    import casadi as ca

    sigma, lam, p = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.shape[0]), ca.MX.sym("p", 0)
    fn = coloured_hessian(sigma * f + ca.dot(lam, g), w, [sigma, lam])
    return ca.Function("nlp_hess_l", [w, p, sigma, lam], [fn(w, sigma, lam)],
                       ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])


def coloured_hessian(e, w, params):
    """The Hessian in w of the scalar e (an expression of w and the symbols params) as a
    function (w, *params) → its upper triangle, by forward-over-reverse products on the
    seeds of a star colouring, each entry read where its colour is alone in its row
    (the direct recovery of a star colouring, Gebremedhin, Manne & Pothen 2005)."""
    import casadi as ca

    nx = w.shape[0]
    grad = ca.gradient(e, w)
    pattern = ca.Function("grad", [w, *params], [grad]).sparsity_jac(0, 0)
    seeds = pattern.star_coloring2()
    colours = seeds.size2()
    colour = np.empty(nx, dtype=int)
    sr, sc = seeds.get_triplet()
    colour[np.asarray(sr, dtype=int)] = np.asarray(sc, dtype=int)
    rows, cols = (np.asarray(v, dtype=int) for v in pattern.get_triplet())
    alone = np.bincount(rows * colours + colour[cols], minlength=nx * colours) == 1
    upper = rows <= cols
    i, j = rows[upper], cols[upper]
    here = alone[i * colours + colour[j]]
    if not np.all(here | alone[j * colours + colour[i]]):
        raise RuntimeError("the colouring is not a star colouring")
    at = np.where(here, i + nx * colour[j], j + nx * colour[i])
    order = np.lexsort((i, j))  # column by column, as CasADi stores the nonzeros
    products = ca.vec(ca.jtimes(grad, w, ca.DM(seeds)))
    upper_sp = ca.Sparsity.triplet(nx, nx, i.tolist(), j.tolist())
    return ca.Function("coloured_hessian", [w, *params], [ca.MX(upper_sp, products[at[order].tolist()])])


def solve_ipopt(job, pb, w0, max_iter, on_iteration, deadline, warm=None):
    """IPOPT on a transcription from w0 (warm: its multipliers (lam_g, lam_x) from the
    round before, for a warm start); its answer simulated again and scored. A trial
    point where a function is not a number (the pole table's domain left) makes IPOPT
    cut its step, as it is built to: CasADi's warning for it is not shown."""
    import casadi as ca

    t0 = time.perf_counter()
    opts = ipopt_options(max_iter, warm is not None)
    lbx, ubx = pb.lbw.copy(), pb.ubw.copy()
    fixed = pb.fixed
    lbx[fixed] = ubx[fixed] = np.clip(np.asarray(w0, dtype=float)[fixed], pb.lbw[fixed],
                                      pb.ubw[fixed])
    args = {"x0": w0, "lbx": lbx, "ubx": ubx, "lbg": pb.lbg, "ubg": pb.ubg}
    if warm is not None:
        args["lam_g0"], args["lam_x0"] = warm
    tick = _ticker(pb.w.shape[0], pb.g.shape[0], on_iteration, deadline)
    opts["iteration_callback"] = tick
    opts["hess_lag"] = block_hessian(pb, pb.threads)
    solver = ca.nlpsol("exact", "ipopt", {"x": pb.w, "f": pb.f, "g": pb.g}, opts)
    sol = solver(**args)
    w, g = np.array(sol["x"]).ravel(), np.array(sol["g"]).ravel()
    stats = solver.stats()
    nc = pb.m.controls.dim
    vault, ev, step = _judged(job, pb.m.controls.controls(w[:nc]))
    defect = float(np.max(np.abs(g[:pb.k * pb.N].reshape(pb.N, pb.k)[:, :10]), initial=0.0))
    return w, g, {"step_change_m": step,
                  "step_converged": abs(step) < problem.STEP_CHECK_HEIGHT_M,
                  "iterations": int(stats["iter_count"]), "status": stats["return_status"],
                  "converged": bool(stats["success"]), "wall_s": time.perf_counter() - t0,
                  "transcription_height_m": float(-sol["f"]), "height_m": ev.height_m,
                  "feasible": ev.feasible, "max_violation": ev.max_violation,
                  "released": vault.pole_released, "release_time_s": vault.release_time_s,
                  "defect": defect, "lam_g": np.array(sol["lam_g"]).ravel(),
                  "lam_x": np.array(sol["lam_x"]).ravel()}


def _judged(job, controls):
    """The simulator's vault of these controls, its score by the optimiser's constraints
    and how far its height moves at a quarter of the step (nan where it does not
    release)."""
    vault = problem.vault(job.scenario, controls)
    step = (problem.check_step(job.scenario, controls, vault).height_change_m
            if vault.pole_released else math.nan)
    return vault, problem.score(job.scenario, vault, job.bounds), step


def vault_times(job, controls):
    """(full steps before the release, row of the smallest chord, max-bend time, release
    time, chord samples) of the vault of these controls."""
    r = problem.vault(job.scenario, controls)
    if not r.pole_released:
        raise ValueError(f"the start does not complete a vault ({r.stop_reason})")
    dt = job.scenario.timestep_s
    T = r.release_time_s
    n = math.floor(T / dt + 1e-9)
    n -= n * dt >= T - 1e-9
    tr = r.trajectory
    chord = np.asarray(tr["chord_m"])
    return n, int(np.argmin(chord)), constraints.max_bend_time(tr["t_s"], chord), T, chord


def bend_rows(chord, within_m):
    """The rows of the chord's local minima within `within_m` of its smallest (the
    smallest first): where two dips are nearly equal the max-bend time, and with it the
    hand narrowing, can start at either."""
    i = int(np.argmin(chord))
    rows = [i] + [k for k in range(2, len(chord) - 1) if k != i and chord[k] <= chord[k - 1]
                  and chord[k] <= chord[k + 1] and chord[k] - chord[i] <= within_m]
    return [k for k in rows if 2 <= k <= len(chord) - 2]


class _Solves:
    """The stages of one start: its iteration budget and deadline, each stage's record
    (`direct.Stage`) and every answer that vaults."""

    def __init__(self, job, m: Model, on_iteration):
        s = job.settings
        self.job, self.m, self.on_iteration = job, m, on_iteration
        self.began = time.perf_counter()
        self.deadline = self.began + s.direct_seconds if s.direct_seconds else None
        self.left = s.direct_iterations
        self.stages = []
        self.answers = []  # (key, order, coordinates, record)
        self.pull = None  # the grids' rows |R u| ≤ ε (`Grid`'s pull), where set

    def spent(self) -> bool:
        return self.left <= 0 or (self.deadline is not None
                                  and time.perf_counter() >= self.deadline)

    def run(self, name, pb, w0, warm=None):
        from mjvault.optimize.direct import Stage

        w, g, rec = solve_ipopt(self.job, pb, w0, min(STAGE_ITERATIONS, self.left),
                                self.on_iteration, self.deadline, warm)
        self.left -= rec["iterations"]
        rec["transcription"] = pb  # (the round its multipliers warm-start next)
        self.stages.append(Stage(name, "ipopt", rec["iterations"], rec["wall_s"],
                                 rec["height_m"], rec["feasible"], rec["converged"], (), 0))
        if rec["released"]:
            key = (rec["feasible"], rec["feasible"] and rec["step_converged"],
                   rec["height_m"] if rec["feasible"] else -rec["max_violation"])
            self.answers.append((key, -len(self.answers), w[:pb.m.controls.dim].copy(), rec))
        return w, g, rec

    def grid(self, u, threads, rounds=None):
        """Grid rounds from the vault of coordinates u, one branch per dip of its chord
        within BRANCH_M of the smallest (`walk`; rounds: a branch's at most, GRID_ROUNDS
        unless given)."""
        n, _, _, T, chord = vault_times(self.job, self.m.controls.controls(u))
        for branch in bend_rows(chord, BRANCH_M):
            self.walk(u, T, n, branch, threads, rounds)

    def walk(self, u, T, n, ib, threads, rounds=None, first=None):
        """Grid rounds of one branch from the vault of coordinates u released at T, on n
        steps with its bend row ib, each on the grid its answer's release step and bend
        row move to, until they stop moving (or `rounds`, GRID_ROUNDS unless given).
        first: (name, point) the first round starts from instead of u's own vault (the
        states of another vault: `poly6_from_free`)."""
        m = self.m
        ub, Tb, nb, branch = u, T, n, ib
        before = None  # the round before and its record
        came_from = None  # the grid of the round before
        for k in range(GRID_ROUNDS if rounds is None else rounds):
            if self.spent() or not 2 <= ib <= nb - 1:
                break
            pb = Grid(m, nb, ib, threads, pull=self.pull)
            warm = None if before is None else pb.warm(*before)
            if k == 0 and first is not None:
                name, w0 = f"{first[0]}, {nb} steps, bend row {ib}", first[1]
            else:
                name, w0 = f"grid, {nb} steps, bend row {ib} (branch {branch})", \
                    pb.guess(ub, Tb)
            w, g, rec = self.run(name, pb, w0, warm)
            if not rec["released"]:
                break
            before = (pb, rec)
            ub, Tb = pb.split(w)
            n_next, touching = pb.moves(w, g)
            ib_next = vault_times(self.job, m.controls.controls(ub))[1] if touching else ib
            if (n_next, ib_next) == (nb, ib):
                break
            if rec["iterations"] == 0 and (n_next, ib_next) == came_from:
                # Unmoved, its point is the answer of the grid before, which sent it
                # here: that grid again from there repeats it (the 68 kg walk cycled
                # between 104 and 105 steps, seven rounds of 0 iterations).
                break
            came_from, nb, ib = (nb, ib), n_next, ib_next

    def accurate(self, threads, start=None):
        """Where the highest feasible answer's height is not converged at the step
        (`problem.check_step`), grid rounds with the vault on the fine step beside the
        grid's (`Grid`'s fine), until its release steps and bend row stop moving: the
        best vault whose height the step does not make. From that answer where it moves
        by less than ACCURACY_FROM_ANSWER_M at a quarter step; else from `start` (the
        start's coordinates) where its vault is feasible and converged at the step: an
        optimum of the grid can lie a metre above the vaults whose height the step does
        not make, a constraint IPOPT then meets from far outside."""
        feasible = [a for a in self.answers if a[0][0]]
        if not feasible:
            return
        # The highest feasible answer, converged at the step or not (a lower one that is
        # can be an answer of another branch: the 4.80 m pole's, 0.09 m lower).
        _, _, u, rec = max(feasible, key=lambda a: (a[0][2], a[1]))
        if rec["step_converged"]:
            return
        m, job = self.m, self.job
        # The first round from the answer's multipliers (its grid's rows; none for the
        # fine vault's): from IPOPT's own start at the answer it took 49 iterations on
        # one solve and 500 (its cap, 316 s) on the same solve with a Hessian rounded
        # otherwise.
        before = (rec["transcription"], rec) if isinstance(rec["transcription"], Grid) else None
        if start is not None and not abs(rec["step_change_m"]) < ACCURACY_FROM_ANSWER_M:
            vault, ev, step = _judged(job, m.controls.controls(start))
            if vault.pole_released and ev.feasible and abs(step) < problem.STEP_CHECK_HEIGHT_M:
                u, before = np.asarray(start, dtype=float), None
        n, ib, _, T, _ = vault_times(job, m.controls.controls(u))
        if before is not None:
            # The answer's own bend row, where its multipliers belong: at a grid optimum
            # two rows' chords can be equal, and the simulator's smallest then the other
            # (the benchmark's pulled poly6 vault: on row 76 the round's answer misses
            # the hand bound by 0.42, on its own row 75 it is the 9.3413 m vault).
            ib = before[0].ib
        hf = m.dt / FINE_DIVISIONS
        fine = problem.vault(job.scenario.replace(timestep_s=hf), m.controls.controls(u))
        if not fine.pole_released:
            return
        Tf = fine.release_time_s
        nf = max(0, math.floor(Tf / hf + 1e-9) - FINE_DIVISIONS)  # the window about Tf
        for _ in range(ACCURACY_ROUNDS):
            if self.spent() or not 2 <= ib <= n - 1:
                break
            pb = Grid(m, n, ib, threads, fine=nf, pull=self.pull)
            warm = None if before is None else pb.warm(*before)
            w, g, rec = self.run(f"accuracy, {n} steps, bend row {ib}, {nf} fine steps", pb,
                                 pb.guess(u, T, Tf), warm)
            (n_next, touching), (Tf_next, nf_next) = pb.moves(w, g), pb.fine_moves(w)
            if not rec["released"] and (n_next, nf_next) == (n, nf):
                break  # (a release at the end of the last step: the next round has it)
            before = (pb, rec)
            u, T = pb.split(w)
            Tf = Tf_next
            ib_next = pb.bend_row(w) if touching else ib
            if (n_next, ib_next, nf_next) == (n, ib, nf):
                break
            n, ib, nf = n_next, ib_next, nf_next

    def outcome(self, message=None, dropped=None):
        """The start's Outcome: its best answer (message: why there is none, if there is
        none; dropped: why the start went no further, its message then)."""
        from mjvault.optimize.direct import Outcome

        wall = time.perf_counter() - self.began
        used = self.job.settings.direct_iterations - self.left
        if not self.answers:
            return Outcome(None, math.nan, math.nan, False, math.inf, math.inf, False,
                           message or "no stage ended in a vault", used, wall,
                           tuple(self.stages))
        _, _, x, rec = max(self.answers, key=lambda a: a[:2])
        status = rec["status"] if dropped is None else f"{dropped} (its answer: {rec['status']})"
        return Outcome(x, rec["height_m"], rec["transcription_height_m"], rec["feasible"],
                       rec["max_violation"], rec["defect"], rec["converged"], status,
                       used, wall, tuple(self.stages))


def solve_start(job, x0, *, on_iteration=None, threads: int = 1, two_phase: bool = True):
    """The exact transcription's answer from the node-basis point x0 (`direct.Outcome`):
    the stages of the module docstring within `direct_iterations` IPOPT iterations in
    all (and `direct_seconds`, where set); of every stage's answer simulated again, the
    one `direct.preference` puts first (feasible, then the highest).

    on_iteration: optional callable(1) at every IPOPT iteration. threads: CasADi
    evaluates the steps of a transcription on this many threads (the answer does not
    depend on how many). two_phase: False leaves out the two-phase stages (grid rounds
    from x0 itself: a start already near a vault of the job's own bounds, which the
    relaxed narrowing would move off).

    The same as `finish_start` of `begin_start`, which the direct phase runs apart so
    that it can compare its starts between the two (`dropped`).
    """
    begun = begin_start(job, x0, on_iteration=on_iteration, threads=threads,
                        two_phase=two_phase)
    return finish_start(job, begun, on_iteration=on_iteration, threads=threads)


@dataclasses.dataclass
class Begun:
    """A start after its two-phase stages (`begin_start`): what `finish_start` goes on
    from, in this process or another (numbers only: no CasADi objects)."""

    x0: np.ndarray  # the start
    x: np.ndarray  # the coordinates the grid rounds start from
    height_m: float  # the last two-phase answer's, by single shooting (nan: none)
    left: int  # IPOPT iterations left
    spent_s: float
    stages: list
    answers: list  # as `_Solves.answers`, their records without the transcription
    ended: str | None = None  # why the start ends here (it does not vault), if it does
    converged: bool = False  # whether IPOPT converged on the answer of height_m


def begin_start(job, x0, *, on_iteration=None, threads: int = 1,
                two_phase: bool = True) -> Begun:
    """The two-phase stages of `solve_start` from x0."""
    s, b = job.settings, job.bounds
    ctl = Poly6(problem.node_basis(job))
    m = model(job.scenario, ctl, b)
    dt = m.dt
    run = _Solves(job, m, on_iteration)
    x = np.asarray(x0, dtype=float)
    height, ended, converged = math.nan, None, False
    try:
        _, _, tb, T, _ = vault_times(job, ctl.controls(x))
        hands = [s.direct_relax_hand_Nm] if s.direct_relax_hand_Nm else []
        if s.direct_tighten == "two-phase" or not hands:
            hands.append(b.hand_torque_release_Nm)
        if not two_phase:
            hands = []
        for hand in hands:
            if run.spent():
                break
            pb = TwoPhase(m, max(PHASE_MIN_STEPS, round(tb / dt)),
                          max(PHASE_MIN_STEPS, round((T - tb) / dt)), hand, threads)
            w, _, rec = run.run(f"two-phase, hand to {hand:g} N m", pb, pb.guess(x, tb, T))
            if rec["released"]:
                x = w[:21]
                tb, T = pb.times(w)
                height, converged = rec["height_m"], rec["converged"]
    except ValueError as exc:  # the start does not vault
        ended = str(exc)
    answers = [(key, order, u, {**rec, "transcription": None})
               for key, order, u, rec in run.answers]
    return Begun(np.asarray(x0, dtype=float), np.asarray(x, dtype=float), height, run.left,
                 time.perf_counter() - run.began, run.stages, answers, ended, converged)


def finish_start(job, begun: Begun, *, on_iteration=None, threads: int = 1,
                 dropped: str | None = None):
    """The grid and accuracy rounds of `solve_start` after `begin_start` (`direct.Outcome`);
    dropped: the reason the start goes no further (`dropped`), its outcome then the best
    of its answers so far with that message."""
    ends = begun.ended is not None or dropped is not None
    m = None if ends else model(job.scenario, Poly6(problem.node_basis(job)), job.bounds)
    run = _Solves(job, m, on_iteration)
    run.began -= begun.spent_s
    if run.deadline is not None:
        run.deadline -= begun.spent_s
    run.left, run.stages, run.answers = begun.left, list(begun.stages), list(begun.answers)
    if ends:
        return run.outcome(begun.ended or dropped, dropped=dropped)
    try:
        if not run.spent():
            run.grid(begun.x, threads)
            run.accurate(threads, start=begun.x0)
    except ValueError as exc:  # the start does not vault
        return run.outcome(str(exc))
    return run.outcome()


def dropped(begun: list[Begun]) -> list[str | None]:
    """Which starts of one direct phase go no further than their two-phase stages, and
    why (None: the start goes on): a start whose two-phase answer lies more than
    DROP_BELOW below the highest start's, or that is the answer of a start before it
    (heights within SAME_HEIGHT of each other, coordinates within SAME_COORDINATES).
    Only answers IPOPT converged on are compared: one where it stopped (seed 183's
    second start: invalid numbers at its first iterate, the start's own 1.77 m vault)
    says nothing of the start's basin. Decided on the answers alone, so that the result
    does not depend on which start finished first or on how many workers ran them."""
    out: list[str | None] = [None] * len(begun)
    heights = [bg.height_m if bg.ended is None and bg.converged else math.nan
               for bg in begun]
    finite = [h for h in heights if math.isfinite(h)]
    if len(finite) < 2:
        return out
    top = max(finite)
    k_top = heights.index(top)
    for k, h in enumerate(heights):
        if not math.isfinite(h):
            continue
        if h < top * (1 - DROP_BELOW):
            out[k] = (f"dropped after the two-phase stage: {h:.4f} m, more than "
                      f"{100 * DROP_BELOW:g} % below start {k_top + 1}'s {top:.4f} m")
            continue
        for j in range(k):
            if out[j] is None and math.isfinite(heights[j]) \
                    and abs(h - heights[j]) <= SAME_HEIGHT * heights[j] \
                    and np.max(np.abs(begun[k].x - begun[j].x)) <= SAME_COORDINATES:
                out[k] = (f"dropped after the two-phase stage: the answer of start {j + 1} "
                          f"({h:.4f} m, coordinates within {SAME_COORDINATES:g})")
                break
    return out


def free_space(job, release_time_s: float, step_s: float = free.STEP_S) -> free.FreeSpace:
    """Free controls with knots every step_s (a whole number of the job's steps) up to
    beyond the latest release grid rounds and then accuracy rounds can move to from
    release_time_s (a step a round); a transcription fixes the knots after its release
    step (`Grid.fixed`)."""
    dt = job.scenario.timestep_s
    if abs(step_s / dt - round(step_s / dt)) > 1e-9 or round(step_s / dt) < 1:
        raise ValueError(f"the knot spacing {step_s} s is not a whole number of steps "
                         f"of {dt} s")
    latest = release_time_s + (GRID_ROUNDS + ACCURACY_ROUNDS + 1) * dt
    return free.FreeSpace(knots=math.ceil(latest / step_s - 1e-9) + 2, step_s=step_s,
                          scales_Nm=problem.node_basis(job).scales_Nm)


def solve_free(job, torques, *, step_s: float = free.STEP_S, on_iteration=None,
               threads: int = 1):
    """The free-control optimum from a vault's torques (poly6 or free; sampled at the
    knots every step_s), by grid rounds on the simulator's grid (the answer of
    `solve_start` is the natural start: its poly6 profile sampled at the knots is a
    piecewise-linear approximation of it, O(step²) away, not the profile itself).
    Returns a `direct.Outcome` whose x is the
    `free.FreeSpace` coordinates, and the space."""
    r = problem.vault(job.scenario, torques)
    if not r.pole_released:
        message = f"the start does not complete a vault ({r.stop_reason})"
        return _Solves(job, None, on_iteration).outcome(message), None
    space = free_space(job, r.release_time_s, step_s)
    m = model(job.scenario, Free(space), job.bounds)
    run = _Solves(job, m, on_iteration)
    try:
        run.grid(space.coordinates(torques), threads)
        run.accurate(threads, start=space.coordinates(torques))
    except ValueError as exc:
        return run.outcome(str(exc)), space
    return run.outcome(), space


# The continuation from free controls into the poly6 subspace (`solve_pulled`): the
# knots' distance from the poly6 profiles bounded by these fractions of the start's, a
# free-control solve each, then the poly6 job solved from the last answer
# (`poly6_from_free`). A fit of a free optimum is no vault near it (at 65 kg the fits of
# two 7.72 m free vaults vault to 1.73 m, 4.2 outside); the continuation moves the vault
# with its torques. At the benchmark, from the free job's answer, these two factors end
# at the highest poly6 vault known (9.3413 m), and so do three other schedules of two to
# five factors (docs/notes/direct-method.md, "The pull as a phase of the job"). (At
# 2 772 N m² and 65 kg the pull ended 0.185 and 0.136 outside, where no poly6 start
# reached a feasible vault either: docs/notes/sweep-points.md.)
PULL_FACTORS = (0.1, 0.01)
# Grid rounds of each factor's free solve: one. Its answer is only the next one's start
# and the poly6 solve's: at the benchmark the rounds walking the bend row took 31 and 78 s
# of the two factors, one round 12 and 7 s, and the poly6 solve from that answer ends at
# the 9.3413 m vault.
PULL_ROUNDS = 1


def pull_rows(space: free.FreeSpace, until_s: float) -> np.ndarray:
    """Rows R, R u the knots up to until_s off the poly6 profiles, joint by joint: the
    knots' values (over the joint's bound) on an orthonormal basis of what no poly6 takes
    at the knot times (R u = 0: the knots are a poly6's samples)."""
    t = np.arange(space.knots) * space.step_s
    keep = np.flatnonzero(t <= until_s + 1e-12)
    if keep.size <= 7:
        raise ValueError(f"{keep.size} knots up to {until_s:.3f} s: a poly6 takes any values")
    q, _ = np.linalg.qr(np.vander(t[keep], 7), mode="complete")
    off = q[:, 7:].T  # (knots − 7) × knots
    R = np.zeros((3 * off.shape[0], space.dim))
    for j in range(3):
        R[j * off.shape[0]:(j + 1) * off.shape[0], j * space.knots + keep] = off
    return R


def solve_pulled(job, torques, poly6_job, *, factors=PULL_FACTORS, rounds=PULL_ROUNDS,
                 step_s: float = free.STEP_S, on_iteration=None, threads: int = 1,
                 two_phase: bool | None = None):
    """The poly6 job's answer reached from a free-control vault by continuation: free
    solves under `job` (grid rounds, at most `rounds` a branch, `Grid`'s pull) with the
    knots' distance from the poly6 profiles |R u| ≤ factor × the start's (`pull_rows`,
    the knots up to a knot past the start's release), factor by factor, each from the
    answer before (its best: feasible first, then the highest); then the poly6 job from
    the last answer (`poly6_from_free`; with two_phase True or False, instead
    `solve_start` from the least-squares fit of its knots, with or without the two-phase
    stages: the fit's own vault is metres lower). Returns the poly6 `direct.Outcome` and
    one record a factor (the distance allowed and reached, height, feasibility, the
    answer's knots; grid rounds only, so the heights are the job's grid's, unchecked at a
    finer step)."""
    r = problem.vault(job.scenario, torques)
    if not r.pole_released:
        message = f"the start does not complete a vault ({r.stop_reason})"
        return _Solves(job, None, on_iteration).outcome(message), []
    space = free_space(job, r.release_time_s, step_s)
    until = r.release_time_s + space.step_s
    R = pull_rows(space, until)
    m = model(job.scenario, Free(space), job.bounds)
    run = _Solves(job, m, on_iteration)
    u = space.coordinates(torques)
    start = float(np.max(np.abs(R @ u)))
    path = []
    for factor in factors:
        if run.spent():
            break
        run.pull = (R, factor * start)
        before = len(run.answers)
        try:
            run.grid(u, threads, rounds)
        except ValueError:  # (the knots end before the release)
            break
        if len(run.answers) == before:
            break
        _, _, u, rec = max(run.answers[before:], key=lambda a: a[:2])
        path.append({"factor": factor, "allowed": factor * start,
                     "distance": float(np.max(np.abs(R @ u))), "height_m": rec["height_m"],
                     "feasible": bool(rec["feasible"]),
                     "max_violation": float(rec["max_violation"]),
                     "knot_step_s": space.step_s, "answer": [float(v) for v in u]})
    if two_phase is None:
        out = poly6_from_free(poly6_job, m, u, until, on_iteration=on_iteration,
                              threads=threads)
    else:
        fit = free.poly6_fit(space.controls(u), until_s=until)
        out = solve_start(poly6_job, problem.node_basis(poly6_job).from_torques(fit),
                          on_iteration=on_iteration, threads=threads, two_phase=two_phase)
    return out, path


def poly6_from_free(job, free_model: Model, u, until_s: float, *, on_iteration=None,
                    threads: int = 1):
    """The poly6 job's answer (`direct.Outcome`) from the free-control vault of
    coordinates u (of `free_model`, its knots near a poly6's, as a pull's answer): the
    first grid round on that vault's grid (release step, bend row) from the
    least-squares poly6 fit of its knots up to until_s and the free vault's own states,
    the defects then only the fit's; grid rounds on from its answer along that branch;
    the accuracy rounds. Multiple shooting keeps the vault where the free one was: the
    fit's own vault from the same knots is metres lower (the benchmark's pull answer of
    9.3490 m: its fit 7.49 m, the fit's solve walking 40 rounds from there, 185 s; from
    the states 9.2684 m at once and 9.3413 m in 20 s)."""
    knots = free_model.controls.controls(u)
    n, ib, _, T, _ = vault_times(job, knots)
    states = Grid(free_model, n, ib).guess(u, T)[free_model.controls.dim:]
    fit = free.poly6_fit(knots, until_s=until_s)
    x = problem.node_basis(job).from_torques(fit)
    m = model(job.scenario, Poly6(problem.node_basis(job)), job.bounds)
    run = _Solves(job, m, on_iteration)
    try:
        run.walk(x, T, n, ib, threads, first=("grid from the free vault's states",
                                              np.r_[x, states]))
        start = run.answers[0][2] if run.answers else None  # the first round's
        run.accurate(threads, start=start)
    except ValueError as exc:
        return run.outcome(str(exc))
    return run.outcome()
