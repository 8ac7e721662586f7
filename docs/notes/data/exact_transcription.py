"""The experiment of docs/notes/direct-method.md "A transcription with exact derivatives".

The benchmark vault written out in CasADi (the TMT equations of `mjvault.reference.tmt`,
the pole's force from a cubic B-spline through the nodes of `mjvault.core.pole.poletable`),
transcribed one RK4 step an interval so that CasADi differentiates every function of
the problem exactly, twice, and IPOPT solves it with its exact Hessian or a
limited-memory one:

1. a two-phase transcription (take-off to maximum bend, maximum bend to release; both
   times variables, the chord's rate zero at the first, no sample shorter, the chord at
   the release value at the second), the hand bound narrowing to `--relax` N m;
2. the same with the benchmark's narrowing to 100 N m;
3. rounds on the simulator's own grid (10 ms steps, the last one of variable length to
   the release; the max-bend time the parabola vertex of
   `mjvault.optimize.constraints.max_bend_time` with the smallest sample's row fixed in
   a round), until the release step and that row stop moving; from every dip of the
   chord within `--branch-mm` of the smallest (the narrowing may start at either), the
   best feasible answer kept. `--tighten grid` leaves out stage 2.

Every answer is re-simulated by `mjvault.core.sim.simulator` and scored by
`mjvault.optimize.problem.evaluate`. The starts are the poly6 node vectors
(`mjvault.optimize.basis.NodeBasis`) in exact-starts.json: the two direct starts of each of
fifteen benchmark searches (seeds 31, 36, 37, 51, 52, 61–70 of one machine).

    python docs/notes/data/exact_transcription.py docs/notes/data/exact-starts.json \
        --start seed51-0 --hessian exact --relax 200 --out FILE
"""

from __future__ import annotations

import argparse
import json
import math
import time

import casadi as ca
import numpy as np

from mjvault.core.pole import poletable
from mjvault.core.scenario import BENCHMARK
from mjvault.core.vaulter.anthropometry import segments
from mjvault.core.vaulter.initial import initial_state
from mjvault.optimize import constraints, problem
from mjvault.optimize.basis import NodeBasis, chebyshev_nodes

G = 9.81
SC = BENCHMARK
SEG = segments(SC.body_mass_kg, SC.body_height_m)
L = SC.pole_length_m
B = SC.pole_stiffness_Nm2
DT = SC.timestep_s
REL = SC.release_chord_fraction * L
_init = initial_state(SC, SEG)
Y0 = np.array(list(_init.qpos) + list(_init.qvel), dtype=float)
BND = {"hand": 600.0, "hand_rel": 100.0, "sh": 500.0, "hip": 300.0, "shp": 2000.0,
       "hipp": 2500.0, "sh_min": -0.5, "sh_max": 3.1, "hip_min": -0.5, "hip_max": 2.6,
       "bar_min": 0.0, "bar_max": 0.8}
BASIS = NodeBasis(1.0, (600.0, 500.0, 300.0))
VINV = np.linalg.inv(np.vander(chebyshev_nodes(BASIS.duration_s), 7))
EXTRAS = ("chord", "chord_rate", "p_chord", "base_t", "tip_t", "hand_z", "shoulder_z",
          "hip_z", "feet_z", "comx", "comz", "vcx", "vcz")
IEX = {k: i for i, k in enumerate(EXTRAS)}


# --- the model --------------------------------------------------------------------------


def spline_tables(nq=200, nnu=201, nu_max=9.8):
    """B-splines over (q, ν) = (sqrt(1 − c/L), μ/q) of p_chord and the end tangents,
    through the pole table's values at a grid; nodes outside its valid cells are
    continued linearly from the last two valid ones (the constraints keep the iterates
    inside, where the table is valid)."""
    tab = poletable.table()
    qg = np.linspace(math.sqrt(1 - poletable.C_OVER_L_MAX), math.sqrt(1 - 0.31), nq)
    nug = np.linspace(-nu_max, nu_max, nnu)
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


SPL = spline_tables()


def model_functions():
    """f(y, τ) → ẏ (TMT, eq. B.16) and the extras at (y, τ), as SX Functions."""
    y = ca.SX.sym("y", 10)
    tau = ca.SX.sym("tau", 3)
    x, z, phi, th, ps = (y[i] for i in range(5))
    v = y[5:]
    a1, a2 = phi, phi - th
    a3 = a2 - ps
    s1, c1, s2, c2, s3, c3 = (ca.sin(a1), ca.cos(a1), ca.sin(a2), ca.cos(a2), ca.sin(a3),
                              ca.cos(a3))
    l1, l2, l3, lt, l5 = SEG.l1_m, SEG.l2_m, SEG.l3_m, SEG.trunk_length_m, SEG.l5_m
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
    m1, m2, m3 = SEG.masses_kg
    i1, i2, i3 = SEG.inertias_kgm2
    M = ca.DM([m1, m1, i1, m2, m2, i2, m3, m3, i3])
    hx, hz = x + l1 * s1, z + l1 * c1
    chord = ca.sqrt(hx * hx + hz * hz)
    ux, uz = hx / chord, hz / chord
    c = chord / L
    mu = tau[0] * L / B
    qn = ca.vertcat(ca.sqrt(1 - c), mu / ca.sqrt(1 - c))
    p_chord = SPL["p_chord"](qn)
    p_normal = mu / c  # exact: the force has no moment about the base
    fx = B / L**2 * (p_chord * ux - p_normal * uz)
    fz = B / L**2 * (p_chord * uz + p_normal * ux)
    t1, t2, t3 = tau[0], tau[1], tau[2]
    f = ca.vertcat(fx, fz - m1 * G, l1 * c1 * fx - l1 * s1 * fz + t1 + t2, 0, -m2 * G,
                   t3 - t2, 0, -m3 * G, -t3)
    qacc = ca.solve(T.T @ ca.diag(M) @ T, T.T @ (f - M * h))
    shoulder_z = z - l2 * c1
    hip_z = shoulder_z - lt * c2
    mt = SEG.total_mass_kg
    rate = T @ v
    extras = ca.vertcat(
        chord, (hx * (v[0] + l1 * c1 * w1) + hz * (v[1] - l1 * s1 * w1)) / chord, p_chord,
        SPL["base_tangent"](qn), SPL["tip_tangent"](qn), hz, shoulder_z, hip_z,
        hip_z - SEG.leg_length_m * c3,
        (m1 * x + m2 * (x - l2 * s1 - l3 * s2) + m3 * (x - l2 * s1 - lt * s2 - l5 * s3)) / mt,
        (m1 * z + m2 * (z - l2 * c1 - l3 * c2) + m3 * (z - l2 * c1 - lt * c2 - l5 * c3)) / mt,
        (m1 * rate[0] + m2 * rate[3] + m3 * rate[6]) / mt,
        (m1 * rate[1] + m2 * rate[4] + m3 * rate[7]) / mt)
    return ca.Function("f", [y, tau], [ca.vertcat(v, qacc)]), ca.Function("ex", [y, tau], [extras])


F, EX = model_functions()


def torque(xnodes, t):
    """(T1, T2, T3) at time t of the poly6 through the node torques x (21,)."""
    powers = ca.vertcat(*[t**k for k in range(6, -1, -1)])
    return ca.vertcat(*[ca.dot(powers, ca.mtimes(ca.DM(VINV), xnodes[7 * i:7 * i + 7]
                                                  * BASIS.scales_Nm[i])) for i in range(3)])


def _rk4_step():
    y, xn, t0, h = ca.SX.sym("y", 10), ca.SX.sym("x", 21), ca.SX.sym("t0"), ca.SX.sym("h")

    def fy(t, yy):
        return F(yy, torque(xn, t))

    k1 = fy(t0, y)
    k2 = fy(t0 + h / 2, y + h / 2 * k1)
    k3 = fy(t0 + h / 2, y + h / 2 * k2)
    k4 = fy(t0 + h, y + h * k3)
    return ca.Function("step", [y, xn, t0, h], [y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])


STEP = _rk4_step()


def _path(y, tau, hand_bound):
    """The benchmark's path constraints at one row and their bounds (lo, hi)."""
    ex = EX(y, tau)
    rows = [
        (tau[0] / hand_bound, -1, 1), (tau[1] / BND["sh"], -1, 1), (tau[2] / BND["hip"], -1, 1),
        (tau[1] * y[8] / BND["shp"], -1, 1), (tau[2] * y[9] / BND["hipp"], -1, 1),
        ((y[3] - BND["sh_max"]) / 3.1, -np.inf, 0), ((BND["sh_min"] - y[3]) / 0.5, -np.inf, 0),
        ((y[4] - BND["hip_max"]) / 2.6, -np.inf, 0), ((BND["hip_min"] - y[4]) / 0.5, -np.inf, 0)]
    rows += [(ex[IEX[k]], 0, np.inf) for k in ("hand_z", "shoulder_z", "hip_z", "feet_z",
                                               "base_t", "tip_t", "p_chord")]
    return ex, rows


def _terminal(ex_release):
    vz = ex_release[IEX["vcz"]]
    apex = ex_release[IEX["comx"]] + ex_release[IEX["vcx"]] * vz / G
    rows = [(ex_release[IEX["chord"]] - REL, 0, 0), (vz, 0, np.inf),
            (apex, BND["bar_min"], BND["bar_max"])]
    return ex_release[IEX["comz"]] + vz * vz / (2 * G), rows


def _stack(rows):
    return (ca.vertcat(*[r[0] for r in rows]), np.array([r[1] for r in rows], dtype=float),
            np.array([r[2] for r in rows], dtype=float))


# --- transcriptions ---------------------------------------------------------------------


def _two_phase_stage(hand_release_Nm):
    """One step of the two-phase transcription: its defect and its end row's constraints
    (the hand bound narrowed where is2 = 1, in phase 2)."""
    yp, y, xn = ca.SX.sym("yp", 10), ca.SX.sym("y", 10), ca.SX.sym("x", 21)
    t0, h, tb, T, chord_b, is2 = (ca.SX.sym(n) for n in ("t0", "h", "tb", "T", "cb", "is2"))
    t = t0 + h
    hb = BND["hand"] + is2 * (t - tb) / (T - tb) * (hand_release_Nm - BND["hand"])
    ex, path = _path(y, torque(xn, t), hb)
    rows = [(e, 0, 0) for e in ca.vertsplit(y - STEP(yp, xn, t0, h))] + path
    rows += [(ex[IEX["chord"]] - chord_b, 0, np.inf), (ex[IEX["chord"]] - REL, -np.inf, 0)]
    g, lo, hi = _stack(rows)
    return ca.Function("stage2", [yp, y, xn, t0, h, tb, T, chord_b, is2], [g]), lo, hi


class TwoPhase:
    """Phase 1 of n1 equal steps to the max bend tb, phase 2 of n2 to the release T."""

    BEND, BELOW_RELEASE = -2, -1  # rows of a stage, from its end

    def __init__(self, n1, n2, hand_release_Nm):
        N = n1 + n2
        xn, tb, T, Ys = ca.MX.sym("x", 21), ca.MX.sym("tb"), ca.MX.sym("T"), ca.MX.sym("Y", 10, N)
        self.w = ca.vertcat(xn, tb, T, ca.vec(Ys))
        h1, h2 = tb / n1, (T - tb) / n2
        t0s = ca.horzcat(ca.DM(np.arange(n1)).T * h1, tb + ca.DM(np.arange(n2)).T * h2)
        hs = ca.horzcat(ca.repmat(h1, 1, n1), ca.repmat(h2, 1, n2))
        yprev = ca.horzcat(ca.DM(Y0), Ys[:, :-1])
        ex_b = EX(Ys[:, n1 - 1], ca.DM.zeros(3))
        stage, lo, hi = _two_phase_stage(hand_release_Nm)
        out = stage.map(N, "serial")(yprev, Ys, ca.repmat(xn, 1, N), t0s, hs, tb, T,
                                     ex_b[IEX["chord"]], ca.DM(np.r_[np.zeros(n1), np.ones(n2)]).T)
        m = out.shape[0]
        LO, HI = np.tile(lo[:, None], (1, N)), np.tile(hi[:, None], (1, N))
        LO[m + self.BEND, n1 - 1] = -np.inf  # the bend row against itself
        HI[m + self.BELOW_RELEASE, N - 1] = np.inf  # the release row: a terminal equality
        _, path0 = _path(ca.DM(Y0), torque(xn, 0.0), BND["hand"])
        height, term = _terminal(EX(Ys[:, N - 1], ca.DM.zeros(3)))
        g, lbg, ubg = _stack(path0[:5] + [(ex_b[IEX["chord_rate"]], 0, 0)] + term
                             + [(T - tb, 0.1, np.inf)])
        self.g = ca.vertcat(ca.vec(out), g)
        self.lbg = np.r_[LO.ravel(order="F"), lbg]
        self.ubg = np.r_[HI.ravel(order="F"), ubg]
        self.f = -height
        self.lbw = np.r_[np.full(21, -2.0), 0.2, 0.5, np.full(10 * N, -np.inf)]
        self.ubw = np.r_[np.full(21, 2.0), 1.0, 1.5, np.full(10 * N, np.inf)]
        self.n1, self.n2 = n1, n2

    def guess(self, xnodes, tb, T):
        ys, y = [], Y0
        for k in range(self.n1 + self.n2):
            t0, h = (k * tb / self.n1, tb / self.n1) if k < self.n1 else \
                (tb + (k - self.n1) * (T - tb) / self.n2, (T - tb) / self.n2)
            y = np.array(STEP(y, xnodes, t0, h)).ravel()
            ys.append(y)
        return np.concatenate([xnodes, [tb, T], np.ravel(ys)])

    def times(self, w):
        return float(w[21]), float(w[22])


def _grid_stage(hand_release_Nm):
    """One 10 ms interval: its defect and the path constraints at its end row."""
    yp, y, xn = ca.SX.sym("yp", 10), ca.SX.sym("y", 10), ca.SX.sym("x", 21)
    t0, h, tb, T, chord_b = (ca.SX.sym(n) for n in ("t0", "h", "tb", "T", "cb"))
    t = t0 + h
    tau = torque(xn, t)
    ex, path = _path(y, tau, BND["hand"])
    narrowed = BND["hand"] + (t - tb) / (T - tb) * (hand_release_Nm - BND["hand"])
    rows = [(e, 0, 0) for e in ca.vertsplit(y - STEP(yp, xn, t0, h))] + path
    rows += [(tau[0] / narrowed, -1, 1), (ex[IEX["chord"]] - chord_b, 0, np.inf),
             (ex[IEX["chord"]] - REL, -np.inf, -1e-6)]
    g, lo, hi = _stack(rows)
    return ca.Function("stage", [yp, y, xn, t0, h, tb, T, chord_b], [g]), lo, hi


class Grid:
    """n full steps of DT and the release step; ib: the row of the smallest chord."""

    NARROWED, BEND, BELOW_RELEASE = -3, -2, -1  # rows of a stage, from its end

    def __init__(self, n, ib, hand_release_Nm=BND["hand_rel"]):
        N = n + 1
        xn, T, Ys = ca.MX.sym("x", 21), ca.MX.sym("T"), ca.MX.sym("Y", 10, N)
        self.w = ca.vertcat(xn, T, ca.vec(Ys))
        hs = ca.horzcat(ca.DM(np.full(n, DT)).T, T - n * DT)
        yprev = ca.horzcat(ca.DM(Y0), Ys[:, :-1])

        def chord(col):
            return EX(Ys[:, col], ca.DM.zeros(3))[IEX["chord"]]

        c0, c1, c2 = chord(ib - 2), chord(ib - 1), chord(ib)  # rows ib − 1, ib, ib + 1
        a = ((c2 - c1) / DT + (c0 - c1) / DT) / (2 * DT)
        b = -(c0 - c1) / DT + a * DT
        tb = ib * DT - b / (2 * a)
        stage, lo, hi = _grid_stage(hand_release_Nm)
        out = stage.map(N, "serial")(yprev, Ys, ca.repmat(xn, 1, N), ca.DM(np.arange(N) * DT).T,
                                     hs, tb, T, c1)
        m = out.shape[0]
        LO, HI = np.tile(lo[:, None], (1, N)), np.tile(hi[:, None], (1, N))
        LO[m + self.NARROWED, :ib - 1], HI[m + self.NARROWED, :ib - 1] = -np.inf, np.inf
        LO[m + self.BEND, ib - 1] = -np.inf
        HI[m + self.BELOW_RELEASE, N - 1] = np.inf
        _, path0 = _path(ca.DM(Y0), torque(xn, 0.0), BND["hand"])
        height, term = _terminal(EX(Ys[:, N - 1], ca.DM.zeros(3)))
        g, lbg, ubg = _stack(path0[:5] + term + [(a, 1e-6, np.inf)])
        self.g = ca.vertcat(ca.vec(out), g)
        self.lbg = np.r_[LO.ravel(order="F"), lbg]
        self.ubg = np.r_[HI.ravel(order="F"), ubg]
        self.f = -height
        self.lbw = np.r_[np.full(21, -2.0), n * DT + 1e-5, np.full(10 * N, -np.inf)]
        self.ubw = np.r_[np.full(21, 2.0), (n + 1) * DT, np.full(10 * N, np.inf)]
        self.n, self.ib, self.m = n, ib, m
        self.tb = ca.Function("tb", [self.w], [tb])

    def guess(self, xnodes, T):
        T = min(max(T, self.lbw[21]), self.ubw[21])
        ys, y = [], Y0
        for k in range(self.n + 1):
            y = np.array(STEP(y, xnodes, k * DT, DT if k < self.n else T - self.n * DT)).ravel()
            ys.append(y)
        return np.concatenate([xnodes, [T], np.ravel(ys)])

    def moves(self, w, g):
        """(release step, bend row) the next round should take, from an answer."""
        T = float(w[21])
        n = self.n + int(T > self.ubw[21] - 1e-6) - int(T < self.lbw[21] + 1e-6)
        bend = g[:self.m * (self.n + 1)].reshape(self.n + 1, self.m)[:, self.m + self.BEND]
        touching = bool(min(bend[self.ib - 2], bend[self.ib]) < 1e-7)
        return n, touching


# --- solving ----------------------------------------------------------------------------


def ipopt(pb, hessian, max_iter):
    opts = {"ipopt.max_iter": max_iter, "ipopt.print_level": 0, "print_time": False,
            "ipopt.tol": 1e-8, "ipopt.constr_viol_tol": 1e-8}
    if hessian == "lbfgs":
        opts.update({"ipopt.hessian_approximation": "limited-memory",
                     "ipopt.limited_memory_max_history": 50})
    return ca.nlpsol("s", "ipopt", {"x": pb.w, "f": pb.f, "g": pb.g}, opts)


def _solve(pb, w0, hessian, max_iter):
    t0 = time.perf_counter()
    solver = ipopt(pb, hessian, max_iter)
    sol = solver(x0=w0, lbx=pb.lbw, ubx=pb.ubw, lbg=pb.lbg, ubg=pb.ubg)
    w, g = np.array(sol["x"]).ravel(), np.array(sol["g"]).ravel()
    ev = problem.evaluate(SC, BASIS.to_torques(w[:21]), constraints.Bounds())
    st = solver.stats()
    return w, g, {"iterations": st["iter_count"], "status": st["return_status"],
                      "wall_s": time.perf_counter() - t0, "transcription_height_m": float(-sol["f"]),
                      "height_m": ev.height_m, "max_violation": ev.max_violation,
                      "release_time_s": ev.release_time_s}


def vault_times(x):
    """(full steps before the release, row of the smallest chord, max-bend time, release
    time, chord samples) of the vault these node torques give."""
    r = problem.vault(SC, BASIS.to_torques(x))
    T = r.release_time_s
    n = math.floor(T / DT + 1e-9)
    n -= n * DT >= T - 1e-9
    tr = r.trajectory
    chord = np.asarray(tr["chord_m"])
    return (n, int(np.argmin(chord)), constraints.max_bend_time(tr["t_s"], chord), T, chord)


def bend_rows(chord, within_m):
    """The rows of the chord's local minima within `within_m` of its smallest: where two
    dips are nearly equal the max-bend time, and with it the hand narrowing, can start at
    either, a choice no gradient sees."""
    i = int(np.argmin(chord))
    rows = [i] + [k for k in range(2, len(chord) - 1) if k != i and chord[k] <= chord[k - 1]
                  and chord[k] <= chord[k + 1] and chord[k] - chord[i] <= within_m]
    return [k for k in rows if 2 <= k <= len(chord) - 2]


def grid_rounds(x, n, ib, T, hessian, max_iter, rounds, log):
    stages = []
    for _ in range(rounds):
        pb = Grid(n, ib)
        w, g, rec = _solve(pb, pb.guess(x, T), hessian, max_iter)
        rec.update(stage="grid", steps=n, bend_row=ib)
        log(rec)
        stages.append(rec)
        x, T = w[:21], float(w[21])
        n_next, touching = pb.moves(w, g)
        ib_next = vault_times(x)[1] if touching else ib
        if (n_next, ib_next) == (n, ib):
            break
        n, ib = n_next, ib_next
    return x, stages


def pipeline(x0, *, hessian="exact", relax_Nm=200.0, max_iter=500, rounds=8,
             branch_m=1e-3, tighten="two-phase", log=print):
    """tighten: "two-phase" (stage 2, then the grid) or "grid" (the grid rounds tighten
    the relaxed answer themselves)."""
    t_all = time.perf_counter()
    stages = []
    x = np.asarray(x0, dtype=float)
    _, _, tb, T, _ = vault_times(x)
    hands = ([relax_Nm] if relax_Nm else []) + [BND["hand_rel"]]
    for hand in hands[:1] if tighten == "grid" and relax_Nm else hands:
        pb = TwoPhase(max(5, round(tb / DT)), max(5, round((T - tb) / DT)), hand)
        w, _, rec = _solve(pb, pb.guess(x, tb, T), hessian, max_iter)
        rec["stage"] = f"two-phase, hand to {hand:g} N m"
        log(rec)
        stages.append(rec)
        x = w[:21]
        tb, T = pb.times(w)
    n, _, _, T, chord = vault_times(x)
    branches = []
    for ib in bend_rows(chord, branch_m):
        xb, rec = grid_rounds(x, n, ib, T, hessian, max_iter, rounds, log)
        for r in rec:
            r["branch"] = ib
        stages += rec
        branches.append((rec[-1]["max_violation"] > constraints.FEASIBILITY_TOL,
                         -rec[-1]["height_m"], rec[-1]["max_violation"], len(branches), xb,
                         rec[-1]))
    *_, x, last = min(branches, key=lambda b: b[:4])
    return {"stages": stages, "iterations": sum(s["iterations"] for s in stages),
            "wall_s": time.perf_counter() - t_all, "height_m": last["height_m"],
            "max_violation": last["max_violation"],
            "feasible": last["max_violation"] <= constraints.FEASIBILITY_TOL,
            "branches": [b[5]["branch"] for b in branches], "x": x.tolist()}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("starts")
    ap.add_argument("--start", required=True)
    ap.add_argument("--hessian", choices=("exact", "lbfgs"), default="exact")
    ap.add_argument("--relax", type=float, default=200.0, help="N m; 0: no relaxed stage")
    ap.add_argument("--max-iter", type=int, default=500)
    ap.add_argument("--branch-mm", type=float, default=1.0,
                    help="grid rounds from every dip of the chord this close to the "
                         "smallest (0: the smallest only)")
    ap.add_argument("--tighten", choices=("two-phase", "grid"), default="two-phase")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    with open(a.starts) as f:
        x0 = json.load(f)[a.start]
    res = pipeline(x0, hessian=a.hessian, relax_Nm=a.relax, max_iter=a.max_iter,
                   branch_m=a.branch_mm * 1e-3, tighten=a.tighten)
    res.update(start=a.start, hessian=a.hessian, relax_Nm=a.relax, branch_mm=a.branch_mm,
               tighten=a.tighten)
    with open(a.out, "w") as f:
        json.dump(res, f, indent=1)
    print(f"{a.start}: {res['height_m']:.7f} m, violation {res['max_violation']:.2g}, "
          f"{res['iterations']} iterations, {res['wall_s']:.0f} s")


if __name__ == "__main__":
    main()
