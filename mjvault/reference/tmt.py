"""The thesis' equations of motion (Appendix B, TMT method) in plain numpy.

An independent reference for `mjvault.core.sim.simulator`: the same vaulter, pole and torques,
with the dynamics derived from the segment coordinates instead of MuJoCo's multibody
algorithms. Conventions are mjvault's (`mjvault.core.vaulter.kinematics`): q = (x, z, φ, θ, ψ),
the arm COM, the absolute arm angle about +y and the shoulder and hip angles about
−y, so the absolute segment angles are a1 = φ, a2 = φ − θ, a3 = φ − θ − ψ (the
thesis' frame is mirrored and writes φ + θ). A segment at absolute angle a has its
axis along d(a) = (sin a, cos a).

Segment coordinates (eq. B.2) as functions of q (eq. B.5, with its l1 read as l2,
the arm COM to shoulder distance, and l3 + l4 the trunk length):

    g(q) = (x1, z1, a1, x2, z2, a2, x3, z3, a3)
    (x2, z2) = (x, z) − l2 d(a1) − l3 d(a2)
    (x3, z3) = (x, z) − l2 d(a1) − (l3 + l4) d(a2) − l5 d(a3)

T = ∂g/∂q (eq. B.7), the convective accelerations h = (∂(T q̇)/∂q) q̇ (eqs. B.9–B.13),
M = diag(m1, m1, I1, m2, m2, I2, m3, m3, I3) (eq. B.3) and the applied forces f
(eqs. B.14–B.15): gravity on z1, z2, z3; the pole force F at the hands on (x1, z1)
with its moment about the arm COM, l1 (cos φ Fx − sin φ Fz), on a1; and the joint
torques as action–reaction pairs on the absolute angles: T1 on a1 (its reaction acts
on the pole tip), T2 on a1 and −T2 on a2, T3 on a2 and −T3 on a3, so that Tᵀ f
carries T1, T2, T3 on φ, θ, ψ. Then eq. B.16:

    Tᵀ M T q̈ = Tᵀ (f − M h).

The vault is integrated by classic RK4 with the pole force (the elastica, warm
started) and the torques evaluated at every stage, and ends as `mjvault.core.sim.simulator`
does: when the chord comes back up to the release chord, an instant located inside
the step by re-integrating the step with the length that reaches it.

The thesis-style baseline (``pole="fsolve"``) solves the elliptic equations of the
elastica for (k, φ_tip) at every stage with `scipy.optimize.fsolve` started from the
previous solution, as the thesis did (its Appendix A, "Pole forces").
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy import optimize, special

from mjvault.core.pole import elastica
from mjvault.core.rk4 import rk4_step
from mjvault.core.scenario import Scenario
from mjvault.core.sim import crossing
from mjvault.core.vaulter import kinematics
from mjvault.core.vaulter.anthropometry import Segments, segments
from mjvault.core.vaulter.initial import initial_state
from mjvault.core.vaulter.kinematics import GRAVITY_MPS2

POLE_SOLVERS = ("elastica", "fsolve")
STOP_RELEASED = "released"
STOP_TIME_LIMIT = "time_limit"


# --- equations of motion (Appendix B) --------------------------------------------------


def body_coordinates(seg: Segments, q) -> np.ndarray:
    """g(q), eq. B.5: the COM (x, z) and absolute angle of arms, trunk, legs, shape (9,)."""
    x, z, phi, theta, psi = (float(v) for v in q)
    a1, a2 = phi, phi - theta
    a3 = a2 - psi
    s1, c1, s2, c2, s3, c3 = math.sin(a1), math.cos(a1), math.sin(a2), math.cos(a2), \
        math.sin(a3), math.cos(a3)
    l2, l3, lt, l5 = seg.l2_m, seg.l3_m, seg.trunk_length_m, seg.l5_m
    return np.array([
        x, z, a1,
        x - l2 * s1 - l3 * s2, z - l2 * c1 - l3 * c2, a2,
        x - l2 * s1 - lt * s2 - l5 * s3, z - l2 * c1 - lt * c2 - l5 * c3, a3,
    ])


def transformation(seg: Segments, q) -> np.ndarray:
    """T = ∂g/∂q, eq. B.7, shape (9, 5)."""
    _, _, phi, theta, psi = (float(v) for v in q)
    a1, a2 = phi, phi - theta
    a3 = a2 - psi
    s1, c1, s2, c2, s3, c3 = math.sin(a1), math.cos(a1), math.sin(a2), math.cos(a2), \
        math.sin(a3), math.cos(a3)
    l2, l3, lt, l5 = seg.l2_m, seg.l3_m, seg.trunk_length_m, seg.l5_m
    return np.array([
        [1.0, 0.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0, 0.0],
        [1.0, 0.0, -l2 * c1 - l3 * c2, l3 * c2, 0.0],
        [0.0, 1.0, l2 * s1 + l3 * s2, -l3 * s2, 0.0],
        [0.0, 0.0, 1.0, -1.0, 0.0],
        [1.0, 0.0, -l2 * c1 - lt * c2 - l5 * c3, lt * c2 + l5 * c3, l5 * c3],
        [0.0, 1.0, l2 * s1 + lt * s2 + l5 * s3, -lt * s2 - l5 * s3, -l5 * s3],
        [0.0, 0.0, 1.0, -1.0, -1.0],
    ])


def convective(seg: Segments, q, v) -> np.ndarray:
    """h = (∂(T q̇)/∂q) q̇, eqs. B.9–B.13, shape (9,): g̈ = T q̈ + h.

    d²/dt² of −l d(a) has the convective part +l d(a) ȧ², so each point below the
    arm COM collects l d(a) ȧ² from every segment axis between it and the arm COM.
    """
    _, _, phi, theta, psi = (float(x) for x in q)
    w1 = float(v[2])
    w2 = w1 - float(v[3])
    w3 = w2 - float(v[4])
    a1, a2 = phi, phi - theta
    a3 = a2 - psi
    l2, l3, lt, l5 = seg.l2_m, seg.l3_m, seg.trunk_length_m, seg.l5_m
    s1, c1, s2, c2, s3, c3 = math.sin(a1), math.cos(a1), math.sin(a2), math.cos(a2), \
        math.sin(a3), math.cos(a3)
    arm = l2 * w1 * w1
    trunk = w2 * w2
    legs = l5 * w3 * w3
    return np.array([
        0.0, 0.0, 0.0,
        arm * s1 + l3 * trunk * s2, arm * c1 + l3 * trunk * c2, 0.0,
        arm * s1 + lt * trunk * s2 + legs * s3, arm * c1 + lt * trunk * c2 + legs * c3, 0.0,
    ])


def mass_diagonal(seg: Segments) -> np.ndarray:
    """The diagonal of M, eq. B.3, shape (9,)."""
    m1, m2, m3 = seg.masses_kg
    i1, i2, i3 = seg.inertias_kgm2
    return np.array([m1, m1, i1, m2, m2, i2, m3, m3, i3])


def applied_forces(seg: Segments, q, hand_force_N, torques_Nm, *,
                   gravity_mps2: float = GRAVITY_MPS2) -> np.ndarray:
    """f, eqs. B.14–B.15 in segment coordinates, shape (9,).

    ``hand_force_N`` = (Fx, Fz), the pole's force on the hands; ``torques_Nm`` =
    (T1, T2, T3), each acting on the distal segment and reacting on the proximal one
    (T1: arms and pole tip).
    """
    phi = float(q[2])
    fx, fz = float(hand_force_N[0]), float(hand_force_N[1])
    t1, t2, t3 = (float(t) for t in torques_Nm)
    m1, m2, m3 = seg.masses_kg
    l1 = seg.l1_m
    hand_moment = l1 * math.cos(phi) * fx - l1 * math.sin(phi) * fz
    return np.array([
        fx, fz - m1 * gravity_mps2, hand_moment + t1 + t2,
        0.0, -m2 * gravity_mps2, t3 - t2,
        0.0, -m3 * gravity_mps2, -t3,
    ])


def accelerations(seg: Segments, q, v, hand_force_N, torques_Nm, *,
                  gravity_mps2: float = GRAVITY_MPS2) -> np.ndarray:
    """q̈ from eq. B.16, Tᵀ M T q̈ = Tᵀ (f − M h), shape (5,)."""
    T = transformation(seg, q)
    mass = mass_diagonal(seg)
    rhs = applied_forces(seg, q, hand_force_N, torques_Nm, gravity_mps2=gravity_mps2)
    rhs -= mass * convective(seg, q, v)
    return np.linalg.solve(T.T @ (mass[:, None] * T), T.T @ rhs)


def energy(seg: Segments, q, v, *, gravity_mps2: float = GRAVITY_MPS2) -> tuple[float, float]:
    """(kinetic, potential) of the vaulter in J, ½ (T q̇)ᵀ M (T q̇) and Σ m g z."""
    g = body_coordinates(seg, q)
    rate = transformation(seg, q) @ np.asarray(v, dtype=float)
    mass = mass_diagonal(seg)
    kinetic = 0.5 * float(rate @ (mass * rate))
    potential = gravity_mps2 * float(mass[1] * g[1] + mass[4] * g[4] + mass[7] * g[7])
    return kinetic, potential


def whole_body_com(seg: Segments, q, v) -> tuple[np.ndarray, np.ndarray]:
    """Whole-body COM position and velocity, each (2,), from g and T q̇."""
    g = body_coordinates(seg, q)
    rate = transformation(seg, q) @ np.asarray(v, dtype=float)
    m = np.array(seg.masses_kg)
    com = (m[0] * g[0:2] + m[1] * g[3:5] + m[2] * g[6:8]) / seg.total_mass_kg
    vcom = (m[0] * rate[0:2] + m[1] * rate[3:5] + m[2] * rate[6:8]) / seg.total_mass_kg
    return com, vcom


def pole_force(hand, force_N: float, force_chord_angle_rad: float) -> tuple[float, float]:
    """The pole's force on the hands, (Fx, Fz) in N.

    Its line of action is the chord direction u turned counter-clockwise (x right,
    z up) by β: the bow lies clockwise of the chord (normal (u_z, −u_x)), and β > 0
    puts the chord on the bow side of the line of action (`mjvault.core.pole.elastica`).
    """
    chord = math.hypot(hand[0], hand[1])
    ux, uz = hand[0] / chord, hand[1] / chord
    cb, sb = math.cos(force_chord_angle_rad), math.sin(force_chord_angle_rad)
    return force_N * (ux * cb - uz * sb), force_N * (ux * sb + uz * cb)


# --- pole solvers ----------------------------------------------------------------------


class ElasticaPole:
    """`mjvault.core.pole.elastica.solve`, warm-started from the previous ok solution."""

    def __init__(self, length_m: float, stiffness_Nm2: float):
        self.length_m = length_m
        self.stiffness_Nm2 = stiffness_Nm2
        self.guess: elastica.PoleState | None = None
        self.solves = 0

    def __call__(self, chord_m: float, tip_moment_Nm: float) -> tuple[str, float, float]:
        """(status, force_N, force_chord_angle_rad) at this chord and tip moment."""
        self.solves += 1
        state = elastica.solve(self.length_m, self.stiffness_Nm2, chord_m, tip_moment_Nm,
                               guess=self.guess)
        if not state.ok:
            return state.status, 0.0, 0.0
        self.guess = state
        return "ok", state.force_N, state.force_chord_angle_rad


def elliptic_residual(unknowns, c_over_L: float, mu: float) -> np.ndarray:
    """The elastica's two equations in (k, φ_tip) (`mjvault.core.pole.elastica`, eqs. E3–E5).

    r1 = sqrt(X² + Y²) − (c/L) A (the chord), r2 = Y A − μ (the tip moment), with
    A = K − F(φ_tip), X = (2E − K) − (2E(φ_tip) − F(φ_tip)), Y = 2 k cos φ_tip.
    """
    k, phi = float(unknowns[0]), float(unknowns[1])
    m = k * k
    K, E = float(special.ellipk(m)), float(special.ellipe(m))
    F, Ep = (float(x) for x in elastica.incomplete_elliptic(phi, m))
    A = K - F
    X = (2.0 * E - K) - (2.0 * Ep - F)
    Y = 2.0 * k * math.cos(phi)
    return np.array([math.hypot(X, Y) - c_over_L * A, Y * A - mu])


class FsolvePole:
    """Thesis-style pole: `scipy.optimize.fsolve` on (k, φ_tip) from the last solution.

    fsolve's forward-difference Jacobian and default tolerance (xtol 1.49e-8), as the
    thesis used MATLAB's fsolve. The first call starts from the exact solution at the
    first chord; afterwards only the previous (k, φ_tip) is used. A solution is
    accepted if fsolve reports convergence, it lies on the first mode (0 < k < 1,
    −3π/2 < φ_tip < π/2), and the pole pushes with both end slopes on the bow side.
    """

    def __init__(self, length_m: float, stiffness_Nm2: float):
        self.length_m = length_m
        self.stiffness_Nm2 = stiffness_Nm2
        self.guess: np.ndarray | None = None
        self.solves = 0

    def __call__(self, chord_m: float, tip_moment_Nm: float) -> tuple[str, float, float]:
        self.solves += 1
        c = chord_m / self.length_m
        if c >= 1.0 - elastica.STRAIGHT_RTOL:
            return "straight", 0.0, 0.0
        mu = tip_moment_Nm * self.length_m / self.stiffness_Nm2
        if self.guess is None:
            first = elastica.solve(self.length_m, self.stiffness_Nm2, chord_m, tip_moment_Nm)
            if not first.ok:
                return first.status, 0.0, 0.0
            self.guess = np.array([first.k, first.phi_tip])
        x, _, ier, _ = optimize.fsolve(elliptic_residual, self.guess, args=(c, mu),
                                       full_output=True)
        k, phi = float(x[0]), float(x[1])
        if ier != 1 or not (0.0 < k < 1.0 and -1.5 * math.pi < phi < 0.5 * math.pi):
            return "no_solution", 0.0, 0.0
        m = k * k
        K = float(special.ellipk(m))
        E = float(special.ellipe(m))
        F, Ep = (float(v) for v in elastica.incomplete_elliptic(phi, m))
        A = K - F
        X = (2.0 * E - K) - (2.0 * Ep - F)
        Y = 2.0 * k * math.cos(phi)
        status, beta, _, _ = elastica.classify(k, phi, X, Y)
        if status != "ok":
            return status, 0.0, 0.0
        self.guess = x
        return "ok", A * A * self.stiffness_Nm2 / self.length_m**2, beta


# --- one vault -------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class TMTVault:
    """One vault integrated with the TMT equations.

    ``t_s`` (n,), ``qpos`` and ``qvel`` (n, 5), ``hand_m`` (n, 2): the samples at
    multiples of the step, the last one at the located release (if released).
    ``height_m`` is the thesis objective max z_com + max(v_z, 0)²/(2g) over the
    samples; ``pole_solves`` counts the pole solutions the vault needed.
    """

    t_s: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    hand_m: np.ndarray
    stop_reason: str
    height_m: float
    release_time_s: float
    min_chord_m: float
    pole_solves: int


class _Dynamics:
    """State derivative with the pole force and torques at the stage's time and state."""

    def __init__(self, seg: Segments, controls, pole):
        self.seg = seg
        self.controls = controls
        self.pole = pole
        self.failure: str | None = None

    def torques(self, t, q, v):
        if hasattr(self.controls, "at"):
            return self.controls.at(t)
        return self.controls.torques(t, q, v)

    def __call__(self, t: float, y: np.ndarray) -> np.ndarray:
        q, v = y[:5], y[5:]
        t1, t2, t3 = self.torques(t, q, v)
        hand = kinematics.hand_point(self.seg.l1_m, q)
        status, force, beta = self.pole(math.hypot(hand[0], hand[1]), t1)
        if status != "ok":
            if self.failure is None:
                self.failure = status
            fx = fz = 0.0
        else:
            fx, fz = pole_force(hand, force, beta)
        qacc = accelerations(self.seg, q, v, (fx, fz), (t1, t2, t3))
        return np.concatenate((v, qacc))


def simulate(scenario: Scenario, controls, *, timestep_s: float | None = None,
             pole: str = "elastica") -> TMTVault:
    """Integrate one vault of this scenario with the TMT equations (eq. B.16).

    ``controls``: `Poly6Torques` (or anything with ``at(t) -> (T1, T2, T3)``, or a
    feedback controller with ``torques(t, qpos, qvel)``). ``timestep_s`` defaults to
    the scenario's. ``pole``: "elastica" (the mjvault solver, warm-started) or
    "fsolve" (the thesis-style solver, `FsolvePole`).
    """
    if pole not in POLE_SOLVERS:
        raise ValueError(f"pole must be one of {POLE_SOLVERS}, got {pole!r}")
    seg = segments(scenario.body_mass_kg, scenario.body_height_m)
    init = initial_state(scenario, seg)
    solver_class = ElasticaPole if pole == "elastica" else FsolvePole
    solver = solver_class(scenario.pole_length_m, scenario.pole_stiffness_Nm2)
    dyn = _Dynamics(seg, controls, solver)
    dt = scenario.timestep_s if timestep_s is None else float(timestep_s)
    release = scenario.release_chord_fraction * scenario.pole_length_m
    n_max = math.floor(scenario.max_time_s / dt + 1e-9)

    y = np.array(init.qpos + init.qvel, dtype=float)
    ts, ys = [0.0], [y]
    chord = kinematics.chord(seg.l1_m, y)
    stop = STOP_TIME_LIMIT
    for n in range(n_max):
        t0 = n * dt
        dyn.failure = None
        y_new = rk4_step(dyn, t0, y, dt)
        failure = dyn.failure
        new_chord = None if failure is not None else kinematics.chord(seg.l1_m, y_new)
        crossed = crossing.release_crossed(chord, new_chord, release, failure, seg.l1_m,
                                           y[:5], y[5:])
        located = crossed and _locate_release(dyn, seg, t0, y, dt, chord, new_chord, release)
        if located:
            ts.append(located[0])
            ys.append(located[1])
            stop = STOP_RELEASED
            break
        if failure is not None:
            stop = "pole_" + failure
            break
        y, chord = y_new, new_chord
        ts.append((n + 1) * dt)
        ys.append(y)

    t = np.array(ts)
    states = np.array(ys)
    q, v = states[:, :5], states[:, 5:]
    hand = np.array([kinematics.hand_point(seg.l1_m, qi) for qi in q])
    return TMTVault(
        t_s=t,
        qpos=q,
        qvel=v,
        hand_m=hand,
        stop_reason=stop,
        height_m=height_objective(seg, t, q, v),
        release_time_s=float(t[-1]),
        min_chord_m=float(np.min(np.hypot(hand[:, 0], hand[:, 1]))),
        pole_solves=solver.solves,
    )


def height_objective(seg: Segments, t, q, v, *, gravity_mps2: float = GRAVITY_MPS2) -> float:
    """max over the samples of z_com + max(v_z, 0)²/(2g) (thesis objective).

    An interior maximum on equal steps is refined by the parabola through its
    neighbours.
    """
    h = np.empty(len(t))
    for i, (qi, vi) in enumerate(zip(q, v)):
        com, vcom = whole_body_com(seg, qi, vi)
        h[i] = com[1] + max(vcom[1], 0.0) ** 2 / (2.0 * gravity_mps2)
    return crossing.peak(h, t)[0]


def _locate_release(dyn, seg, t0, y0, dt, c0, c1, target):
    """(t, y) where the chord reaches ``target`` within the step, or None.

    Each trial re-integrates one RK4 step of length τ from the step's start
    (`mjvault.core.sim.crossing.locate`: regula falsi, bisection after a trial in which the
    pole went straight).
    """

    def trial(tau):
        dyn.failure = None
        y = rk4_step(dyn, t0, y0, tau)
        if dyn.failure is not None:
            return None, None
        return kinematics.chord(seg.l1_m, y) - target, y

    found = crossing.locate(trial, dt, c0 - target, None if c1 is None else c1 - target, target)
    dyn.failure = None
    if found is None:
        return None
    return t0 + found[0], found[1]
