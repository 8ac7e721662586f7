"""The simulation's passive-force callback, compiled (optional; same results to the bit).

`mjvault.core.sim.simulator` runs MuJoCo's passive-force callback four times per RK4 step. In
Python that callback, and MuJoCo's call into Python, take most of a vault's time. The C
source beside this module (poleforce.c) does the same operations in the same order as
the Python callback and the pole table's scalar path, compiled without fused
multiply-adds, so a vault is the same to the last bit either way (tests/test_poleforce.py
compares them). Where the table has no valid patch the C callback raises a flag and the
step is integrated again with the Python callback, which solves the elastica.

The library is compiled once per machine with the C compiler (`$CC`, else `cc`) into
the user's cache (`$MJVAULT_CACHE_DIR`, else `$XDG_CACHE_HOME/mjvault`, else
`~/.cache/mjvault`), named by a hash of the source, the compiler command, the MuJoCo
version and the platform, and written atomically, so that worker processes can race
for it. With no compiler, or with `MJVAULT_COMPILED=0`, everything runs in Python:
slower, not different. `backend()` says which one runs.
"""

from __future__ import annotations

import ctypes
import dataclasses
import functools
import hashlib
import os
import pathlib
import platform
import shlex
import subprocess
import sys
import tempfile
import threading

import mujoco

SOURCE = pathlib.Path(__file__).with_name("poleforce.c")
MODE_COMPILED, MODE_PYTHON = 0, 1
FLAGS = ("-O2", "-fPIC", "-shared", "-ffp-contract=off", "-fno-builtin", "-fno-fast-math")
# The signature of a compiled controls function (poleforce.c `mjv_torques_fn`):
# torques(controls, t, qpos, qvel, out[3]).
TORQUES_FN = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_double, ctypes.c_void_p,
                              ctypes.c_void_p, ctypes.c_void_p)
PYTHON_FN = ctypes.CFUNCTYPE(None)


class Params(ctypes.Structure):
    """Mirror of `mjv_params` in poleforce.c: one per Simulator, found through userdata."""

    _fields_ = [
        ("l1", ctypes.c_double),
        ("inv_length", ctypes.c_double),
        ("moment_scale", ctypes.c_double),
        ("force_scale", ctypes.c_double),
        ("c_min", ctypes.c_double),
        ("c_max", ctypes.c_double),
        ("q_min", ctypes.c_double),
        ("q_step", ctypes.c_double),
        ("nu_min", ctypes.c_double),
        ("nu_step", ctypes.c_double),
        ("q_cells", ctypes.c_int),
        ("nu_cells", ctypes.c_int),
        ("valid", ctypes.c_void_p),
        ("coefficients", ctypes.c_void_p),
        ("miss", ctypes.c_int),
        ("mode", ctypes.c_int),
        ("torques", ctypes.c_void_p),
        ("controls", ctypes.c_void_p),
        ("python", ctypes.c_void_p),
    ]


@dataclasses.dataclass(frozen=True)
class CompiledControls:
    """Controls in compiled form: a `TORQUES_FN` address and its parameters.

    function: address of `void torques(const void* params, double t, const double*
      qpos, const double* qvel, double out[3])`, the same operations in the same order
      as the controls' Python `torques`; params: a ctypes object the function reads
      (kept alive by this value).
    """

    function: int
    params: object


def _cache_dir() -> pathlib.Path:
    explicit = os.environ.get("MJVAULT_CACHE_DIR")
    if explicit:
        return pathlib.Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return pathlib.Path(base) / "mjvault"


def _command(flags=FLAGS) -> list[str]:
    include = pathlib.Path(mujoco.__file__).parent / "include"
    return [*shlex.split(os.environ.get("CC", "cc")), *flags, f"-I{include}"]


def _compile(source_path: pathlib.Path, flags=FLAGS, timeout_s: float = 120.0) -> pathlib.Path:
    """The compiled library's path, compiling it first if needed (raises on failure)."""
    source = source_path.read_bytes()
    command = _command(flags)
    # A cache shared between machines (a network home) may serve other architectures.
    key = hashlib.sha256(
        source + "\0".join(command).encode() + mujoco.__version__.encode()
        + f"{sys.platform}-{platform.machine()}".encode()
    ).hexdigest()[:16]
    directory = _cache_dir()
    target = directory / f"{source_path.stem}-{key}.so"
    if target.exists():
        return target
    directory.mkdir(parents=True, exist_ok=True)
    fd, partial = tempfile.mkstemp(dir=directory, prefix=target.name, suffix=".part")
    os.close(fd)
    try:
        subprocess.run([*command, str(source_path), "-o", partial, "-lm"], check=True,
                       capture_output=True, timeout=timeout_s)
        os.replace(partial, target)
    finally:
        if os.path.exists(partial):
            os.unlink(partial)
    return target


def enabled() -> bool:
    """False where `MJVAULT_COMPILED=0` asks for the Python callbacks."""
    return os.environ.get("MJVAULT_COMPILED", "1") != "0"


def compiled_path(source_path, *, flags=FLAGS, timeout_s: float = 120.0) -> pathlib.Path | None:
    """The C file compiled with these flags (once per machine, in the cache shared with
    the callback's library), or None where it cannot be (no compiler, a failure, or
    `MJVAULT_COMPILED=0`)."""
    if not enabled():
        return None
    try:
        return _compile(pathlib.Path(source_path), tuple(flags), timeout_s)
    except (OSError, subprocess.SubprocessError):
        return None


@functools.cache
def compile_library(source_path: pathlib.Path) -> ctypes.CDLL | None:
    """The C file `source_path` compiled (once per machine, cached) and loaded, or None
    where it cannot be (no compiler, `MJVAULT_COMPILED=0`): Python then runs."""
    if not enabled():
        return None
    try:
        return ctypes.CDLL(str(_compile(pathlib.Path(source_path))))
    except (OSError, subprocess.SubprocessError):
        return None


@functools.cache
def library() -> ctypes.CDLL | None:
    """The compiled callback's library, or None where it cannot be had (Python then runs)."""
    lib = compile_library(SOURCE)
    if lib is None or lib.mjv_params_size() != ctypes.sizeof(Params):
        return None
    return lib


# Events of the compiled step loop (poleforce.c `mjv_steps`).
STEPS_DONE, STEPS_MISS, STEPS_UNSTABLE, STEPS_NEAR_RELEASE = 0, 1, 2, 3


@functools.cache
def mj_step_address() -> int:
    """Address of MuJoCo's own `mj_step` (the library the bindings loaded), for the
    compiled step loop."""
    path = pathlib.Path(mujoco.__file__).parent / f"libmujoco.so.{mujoco.__version__}"
    lib = ctypes.CDLL(str(path))
    return ctypes.cast(lib.mj_step, ctypes.c_void_p).value


@functools.cache
def step_loop():
    """The compiled step loop `mjv_steps` with its argument types, or None."""
    lib = library()
    if lib is None:
        return None
    fn = lib.mjv_steps
    ptr = ctypes.c_void_p
    fn.argtypes = [ptr, ptr, ptr, ctypes.c_int, ctypes.c_int, ctypes.c_double, ctypes.c_double,
                   ctypes.c_double, ptr, ptr, ptr, ctypes.POINTER(ctypes.c_int),
                   ctypes.POINTER(ctypes.c_double)]
    fn.restype = ctypes.c_int
    return fn


def poly6_function() -> int | None:
    """Address of the compiled poly6 torques (`mjv_poly6`), or None without the library."""
    lib = library()
    return None if lib is None else ctypes.cast(lib.mjv_poly6, ctypes.c_void_p).value


def backend() -> str:
    """"compiled" or "python": which passive-force callback the simulation runs."""
    return "compiled" if library() is not None else "python"


# ---------------------------------------------------------------------------------------
# The process's one passive-force callback.
#
# MuJoCo calls a single passive-force callback for every model in the process. mjvault
# installs one that depends on no simulation. With the compiled library it is
# `mjv_passive`, which finds the parameters of the vault it is called for in that
# vault's own mjData (userdata[0], the address of the owning Simulator's `Params`).
# Without the library it is a C entry made by ctypes into `_python_dispatch`, which
# looks the mjData's address up among the live Simulators (a Python callable given to
# MuJoCo directly would fail for the mjData that compiling a model makes). Any other
# mjData (another model's, or one compiling) gets no pole force.

_python_callbacks: dict[int, object] = {}  # mjData address -> callback(), no library only
_install_lock = threading.Lock()
_hook = None
_PASSIVE_FN = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)


def _python_dispatch(m, d):
    callback = _python_callbacks.get(d)
    if callback is not None:
        callback()


_python_hook = _PASSIVE_FN(_python_dispatch)


def install() -> None:
    """Install the dispatching passive-force callback (once; again if it was replaced)."""
    global _hook
    with _install_lock:
        if _hook is None:
            lib = library()
            _hook = lib.mjv_passive if lib is not None else _python_hook
        if mujoco.get_mjcb_passive() is not _hook:
            mujoco.set_mjcb_passive(_hook)


def compiled_dispatch() -> bool:
    """Whether the installed dispatcher is the compiled one (it can run compiled controls)."""
    install()
    return _hook is not _python_hook


def register(address: int, callback) -> None:
    """Make `callback()` the pole-force callback of the mjData at `address` (its
    `_address`; used only where the dispatcher is Python)."""
    _python_callbacks[address] = callback


def unregister(address: int, callback) -> None:
    """Forget `callback` (if it is still the one registered at `address`)."""
    if _python_callbacks.get(address) is callback:
        del _python_callbacks[address]
