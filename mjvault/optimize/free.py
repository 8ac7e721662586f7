"""Free controls: joint torques piecewise linear between values at evenly spaced knots.

The poly6 profiles of the thesis are a 21-dimensional subspace of the torques a vaulter
could apply. Free controls, each torque's value at a knot every `step_s` seconds from
take-off (linear between knots, constant after the last), span far more. They do not
contain the poly6 profiles (a poly6 is not piecewise linear) but approximate any of them
to O(step²), so their optimum, up to that, says how much the thesis' exchange format
gives up; a free optimum found by a local solve is a lower bound on it (docs/RESULTS.md).
They are an optimiser's relaxation, not an exchange format;
the direct method (mjvault.optimize.direct) solves in either space.

Where the simulator has its compiled callback, the torques run inside it through
`NodeTorques.compiled` (free.c beside this module: the same operations in the same
order as `NodeTorques.torques`).
"""

from __future__ import annotations

import ctypes
import dataclasses
import functools
import math
import pathlib

import numpy as np

from mjvault.core.controls import JOINTS, Poly6Torques, TorquesError
from mjvault.core.sim import poleforce

KNOTS = 64  # MJV_FREE_KNOTS in free.c: at most this many knots per joint
STEP_S = 0.05  # the default knot spacing: 5 steps of the benchmark's 10 ms


@dataclasses.dataclass(frozen=True)
class NodeTorques:
    """Torques (N m) at t = 0, step_s, 2 step_s, ...; hand, shoulder, hip."""

    step_s: float
    hand: tuple[float, ...]
    shoulder: tuple[float, ...]
    hip: tuple[float, ...]

    def __post_init__(self):
        if not (self.step_s > 0.0 and math.isfinite(self.step_s)):
            raise ValueError(f"step_s must be positive and finite, got {self.step_s!r}")
        n = len(self.hand)
        for name in JOINTS:
            values = tuple(float(v) for v in getattr(self, name))
            if len(values) != n or n < 2:
                raise ValueError(f"{name}: need the same number (≥ 2) of knots for every joint")
            if not all(math.isfinite(v) for v in values):
                raise ValueError(f"{name}: knot torques must be finite")
            object.__setattr__(self, name, values)

    @property
    def knots(self) -> int:
        return len(self.hand)

    def torques(self, t, qpos=None, qvel=None):
        h = self.step_s
        return (_pwl(t, h, self.hand), _pwl(t, h, self.shoulder), _pwl(t, h, self.hip))

    def as_vector(self) -> np.ndarray:
        return np.array(self.hand + self.shoulder + self.hip)

    def to_json_dict(self, actuators: str = "torque") -> dict:
        """The TORQUES.json structure of free controls (joint torques only)."""
        if actuators != "torque":
            raise ValueError("free controls are joint torques (actuators = \"torque\")")
        return {"basis": "free", "step_s": self.step_s,
                "knots": {j: list(getattr(self, j)) for j in JOINTS}}

    @classmethod
    def from_json_dict(cls, data) -> NodeTorques:
        """Parse a TORQUES.json of basis "free"; errors name the offending field."""
        if not isinstance(data, dict):
            raise TorquesError("torques", "must be a JSON object")
        unknown = set(data) - {"basis", "step_s", "knots"}
        if unknown:
            raise TorquesError(min(unknown), "unknown key")
        if data.get("basis") != "free":
            raise TorquesError("basis", f"must be \"free\", got {data.get('basis')!r}")
        step = data.get("step_s")
        if isinstance(step, bool) or not isinstance(step, (int, float)) or not (
                math.isfinite(step) and step > 0):
            raise TorquesError("step_s", f"must be a positive number, got {step!r}")
        knots = data.get("knots")
        if not isinstance(knots, dict):
            raise TorquesError("knots", "must be an object with hand, shoulder, hip")
        unknown = set(knots) - set(JOINTS)
        if unknown:
            raise TorquesError(f"knots.{min(unknown)}", "unknown joint")
        for j in JOINTS:
            values = knots.get(j)
            if not isinstance(values, list) or len(values) < 2 or not all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                    for v in values):
                raise TorquesError(f"knots.{j}", "must be a list of at least 2 finite numbers")
            if len(values) != len(knots[JOINTS[0]]):
                raise TorquesError(f"knots.{j}", "must have as many knots as knots.hand")
        return cls(float(step), *(tuple(float(v) for v in knots[j]) for j in JOINTS))

    def largest_torques_Nm(self, duration_s: float) -> tuple[float, float, float]:
        """max |T(t)| of each joint over 0 ≤ t ≤ duration_s, N m (piecewise linear: the
        largest knot value up to the first knot at or past duration_s)."""
        last = min(self.knots, math.ceil(duration_s / self.step_s - 1e-9) + 1)
        return tuple(max(abs(v) for v in getattr(self, j)[:max(last, 1)]) for j in JOINTS)

    def compiled(self) -> poleforce.CompiledControls | None:
        """The compiled form of `torques` (free.c), or None (then Python runs it)."""
        if type(self) is not NodeTorques:
            return None
        lib = _library()
        if lib is None or self.knots > KNOTS:
            return None
        p = _FreeParams(n_knots=self.knots, step=self.step_s)
        for name in JOINTS:
            getattr(p, name)[:self.knots] = getattr(self, name)
        return poleforce.CompiledControls(ctypes.cast(lib.mjv_free, ctypes.c_void_p).value, p)


def sample(torques, step_s: float, knots: int) -> NodeTorques:
    """Any controls that do not depend on the state (poly6, free) at the knots."""
    t = [k * step_s for k in range(knots)]
    values = np.array([torques.torques(ti, None, None) for ti in t]).T
    return NodeTorques(step_s, *(tuple(float(v) for v in row) for row in values))


@dataclasses.dataclass(frozen=True)
class FreeSpace:
    """Free controls through coordinates u = knot torque / the joint's bound (the
    direct method's control space, like `direct.Poly6Space` for poly6)."""

    knots: int
    step_s: float = STEP_S
    scales_Nm: tuple[float, float, float] = (600.0, 500.0, 300.0)

    @property
    def dim(self) -> int:
        return 3 * self.knots

    def support(self, t0: float, t1: float) -> np.ndarray:
        """The coordinates the torques over [t0, t1] depend on (with one knot to spare
        on each side)."""
        first = max(math.floor(t0 / self.step_s) - 1, 0)
        last = min(math.floor(t1 / self.step_s) + 2, self.knots - 1) if math.isfinite(t1) \
            else self.knots - 1
        first = min(first, last)
        k = np.arange(first, last + 1)
        return np.concatenate([k + j * self.knots for j in range(3)])

    def controls(self, u) -> NodeTorques:
        u = np.asarray(u, dtype=float).reshape(3, self.knots)
        return NodeTorques(self.step_s, *(tuple(float(v) for v in u[i] * self.scales_Nm[i])
                                          for i in range(3)))

    def coordinates(self, torques) -> np.ndarray:
        if isinstance(torques, NodeTorques) and torques.knots == self.knots \
                and torques.step_s == self.step_s:
            nodes = torques
        else:
            nodes = sample(torques, self.step_s, self.knots)
        return np.concatenate([np.asarray(getattr(nodes, j)) / s
                               for j, s in zip(JOINTS, self.scales_Nm)])


def poly6_fit(torques: NodeTorques, until_s: float | None = None) -> Poly6Torques:
    """The least-squares poly6 profiles through the knot torques (a start for a poly6
    solve from a free-control optimum); with until_s, through the knots up to until_s
    only (e.g. a knot past the release: the knots after it move nothing)."""
    t = np.arange(torques.knots) * torques.step_s
    keep = np.ones(t.size, bool) if until_s is None else t <= until_s + 1e-12
    coeffs = [np.polyfit(t[keep], np.asarray(getattr(torques, j))[keep], 6) for j in JOINTS]
    return Poly6Torques(*(tuple(float(c) for c in row) for row in coeffs))


class _FreeParams(ctypes.Structure):
    """Mirror of `mjv_free_params` in free.c."""

    _fields_ = [
        ("n_knots", ctypes.c_int),
        ("step", ctypes.c_double),
        ("hand", ctypes.c_double * KNOTS),
        ("shoulder", ctypes.c_double * KNOTS),
        ("hip", ctypes.c_double * KNOTS),
    ]


@functools.cache
def _library():
    lib = poleforce.compile_library(pathlib.Path(__file__).with_name("free.c"))
    if lib is None or lib.mjv_free_params_size() != ctypes.sizeof(_FreeParams):
        return None
    return lib


def _pwl(t, h, v):
    if t <= 0.0:
        return v[0]
    x = t / h
    n = len(v)
    if x >= float(n - 1):
        return v[n - 1]
    i = int(x)
    w = x - float(i)
    return v[i] + w * (v[i + 1] - v[i])
