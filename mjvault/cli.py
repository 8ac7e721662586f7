"""The `mjvault` command line: thin wrappers that parse, call the library and print.

    mjvault pole --length L --stiffness B --chord C --tip-moment M [--json]
    mjvault simulate [SCENARIO.toml] --torques TORQUES.json --out DIR

Exit status: 0 done; 1 the pole has no valid solution for valid inputs, or an
unexpected error (one line; set MJVAULT_DEBUG=1 for the traceback); 2 bad input
(one line on stderr naming the argument or key; nothing is written).
"""

import argparse
import json
import math
import os
import sys

# Headless rendering backend; must be chosen before anything imports mujoco.
os.environ.setdefault("MUJOCO_GL", "egl")

# Sections a job file may carry; `simulate` reads only [scenario].
SIMULATE_SECTIONS = ("scenario", "optimizer")
POLE_OUTPUTS = (
    "force_N",
    "energy_J",
    "force_chord_angle_rad",
    "base_tangent_rad",
    "tip_tangent_rad",
)
POLE_STATUS_MEANING = {
    "straight": "the pole is straight at this chord; no compressive solution",
    "pulling": "the force along the chord would be tensile: the pole would pull the hands",
    "no_solution": "no single-bow (first-mode) elastica carries these loads",
    "reverse_bend": "the pole would have to bend the other way",
}


class UsageError(Exception):
    """Bad input: reported as one line on stderr, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise UsageError(message.removeprefix("argument "))


def main(argv=None) -> int:
    """Run the command line with `argv` (default sys.argv[1:]); returns the exit status."""
    parser = _build_parser()
    try:
        args = parser.parse_args(argv)
        return args.run(args)
    except UsageError as exc:
        _error_line(str(exc))
        return 2
    except SystemExit as exc:  # --help, --version
        return exc.code if isinstance(exc.code, int) else 0
    except KeyboardInterrupt:
        _error_line("interrupted")
        return 130
    except Exception as exc:
        if os.environ.get("MJVAULT_DEBUG", "") not in ("", "0"):
            raise
        _error_line(f"unexpected error: {type(exc).__name__}: {exc} (MJVAULT_DEBUG=1 for details)")
        return 1


def _build_parser() -> argparse.ArgumentParser:
    from mjvault import __version__

    parser = _Parser(prog="mjvault", description="Pole-vault simulation on MuJoCo.")
    parser.add_argument("--version", action="version", version=f"mjvault {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="command")

    pole = commands.add_parser(
        "pole",
        help="solve the elastica pole for one chord and tip moment",
        description="Static elastica of a pinned pole: force, angles and strain energy "
        "for a chord length and a tip moment (positive bends the pole further).",
    )
    pole.add_argument("--length", type=float, required=True, metavar="L", help="pole length, m")
    pole.add_argument(
        "--stiffness", type=float, required=True, metavar="B", help="flexural stiffness, N m²"
    )
    pole.add_argument(
        "--chord", type=float, required=True, metavar="C", help="base-to-tip distance, m"
    )
    pole.add_argument(
        "--tip-moment", type=float, required=True, metavar="M", help="tip moment, N m"
    )
    pole.add_argument("--json", action="store_true", help="print one JSON object")
    pole.set_defaults(run=_run_pole)

    simulate = commands.add_parser(
        "simulate",
        help="simulate one vault and write result.json and trajectory.csv",
        description="Simulate one vault with given joint torques. Writes DIR/result.json "
        "(height, apex, release, stop reason, energy ledger, inputs, versions) and "
        "DIR/trajectory.csv.",
    )
    simulate.add_argument(
        "scenario",
        nargs="?",
        metavar="SCENARIO.toml",
        help="scenario file with a [scenario] table (default: the built-in benchmark)",
    )
    simulate.add_argument(
        "--torques",
        required=True,
        metavar="TORQUES.json",
        help='poly6 joint torques: {"basis": "poly6", "coefficients": {"hand": [A..G], ...}}',
    )
    simulate.add_argument("--out", required=True, metavar="DIR", help="output directory")
    simulate.set_defaults(run=_run_simulate)
    return parser


def _run_pole(args) -> int:
    _check_positive("--length", args.length)
    _check_positive("--stiffness", args.stiffness)
    _check_positive("--chord", args.chord)
    if args.chord >= args.length:
        raise UsageError(
            f"--chord: must be less than --length ({args.length:g}), got {args.chord:g}"
        )
    if not math.isfinite(args.tip_moment):
        raise UsageError(f"--tip-moment: must be finite, got {args.tip_moment:g}")

    from mjvault import elastica

    state = elastica.solve(args.length, args.stiffness, args.chord, args.tip_moment)
    ok = state.status == "ok"
    record = {
        "length_m": args.length,
        "stiffness_Nm2": args.stiffness,
        "chord_m": args.chord,
        "tip_moment_Nm": args.tip_moment,
        "status": state.status,
    }
    record.update({name: getattr(state, name) if ok else None for name in POLE_OUTPUTS})
    if args.json:
        from mjvault.io import dumps_json

        sys.stdout.write(dumps_json(record))
    else:
        print(_pole_text(args, state))
    return 0 if ok else 1


def _pole_text(args, state) -> str:
    inputs = (
        f"pole L = {args.length:g} m, B = {args.stiffness:g} N m², "
        f"chord {args.chord:g} m, tip moment {args.tip_moment:g} N m"
    )
    if state.status != "ok":
        meaning = POLE_STATUS_MEANING.get(state.status, "no valid solution")
        return f"{inputs}\nstatus         {state.status} ({meaning})"
    beta, base, tip = state.force_chord_angle_rad, state.base_tangent_rad, state.tip_tangent_rad
    return (
        f"{inputs}\n"
        "status         ok\n"
        f"force          {state.force_N:.6g} N, line of action {beta:.6g} rad from the chord\n"
        f"tangents       base {base:.6g} rad, tip {tip:.6g} rad (from the chord)\n"
        f"strain energy  {state.energy_J:.6g} J"
    )


def _run_simulate(args) -> int:
    from mjvault import config, io
    from mjvault.scenario import BENCHMARK

    try:
        scenario = (
            BENCHMARK
            if args.scenario is None
            else config.load_scenario(args.scenario, allowed_sections=SIMULATE_SECTIONS)
        )
    except config.ConfigError as exc:
        raise UsageError(str(exc)) from None
    torques = _load_torques(args.torques)
    try:
        out_dir = io.prepare_out_dir(args.out)
    except io.OutputError as exc:
        raise UsageError(f"--out: {exc}") from None

    from mjvault.simulate import simulate

    result = simulate(scenario, torques)
    paths = io.write_simulation(out_dir, scenario=scenario, torques=torques, result=result)
    ledger = result.ledger
    print(
        f"height          {result.height_m:.4f} m (apex x {result.apex_x_m:.4f} m)\n"
        f"release         {result.release_time_s:.4f} s, stop reason: {result.stop_reason}\n"
        f"energy          initial {ledger.initial_J:.2f} J, residual {ledger.residual_J:.3g} J\n"
        f"wrote           {', '.join(str(p) for p in paths)}"
    )
    return 0


def _load_torques(path):
    from mjvault.torques import Poly6Torques, TorquesError

    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except FileNotFoundError:
        raise UsageError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"{path}: cannot read ({exc})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise UsageError(f"{path}: not valid JSON: {exc}") from None
    try:
        return Poly6Torques.from_json_dict(data)
    except TorquesError as exc:
        raise UsageError(f"{path}: {exc}") from None


def _check_positive(flag, value):
    if not (math.isfinite(value) and value > 0):
        raise UsageError(f"{flag}: must be a positive finite number, got {value:g}")


def _error_line(message):
    # One line, whatever the message holds, so that scripts can read it.
    print(f"mjvault: {' '.join(message.split())}", file=sys.stderr)
