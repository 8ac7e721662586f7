"""The `mjvault` command line: thin wrappers that parse, call the library and print.

    mjvault pole --length L --stiffness B --chord C --tip-moment M [--json]
    mjvault simulate [SCENARIO.toml] --torques TORQUES.json --out DIR [--render] [--plot]
    mjvault optimize JOB.toml --out DIR [--seed N] [--workers N] [--resume | --overwrite]
                     [--start T.json] [--quiet] [--render] [--plot]
    mjvault sweep SWEEP.toml --out DIR [--values V1,V2,...] [--seeds N] [--job JOB.toml]
                  [--scheduler ADDRESS | --workers N] [--quiet]
    mjvault render RUN_DIR --out renders/NAME.mp4 [--fps 30] [--width W --height H] [--slowmo K]
    mjvault plot RUN_DIR|SWEEP_DIR [--out DIR]
    mjvault validate beam-chain [--links 8,16,32,64] [--json] [--out DIR]
    mjvault validate tmt [--json]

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

# Torque profiles beyond this within the scenario's max_time_s are refused as input:
# a polynomial may grow far past any joint's torque after the release (the example
# torques reach 1e7 N m at 3 s), but past this the vault's numbers measure only
# floating-point overflow.
MAX_INPUT_TORQUE_NM = 1e12

POLE_OUTPUTS = (
    "force_N",
    "energy_J",
    "force_chord_angle_rad",
    "base_tangent_rad",
    "tip_tangent_rad",
)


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
    _add_output_switches(simulate)
    simulate.set_defaults(run=_run_simulate)

    optimize = commands.add_parser(
        "optimize",
        help="optimise the 21 torque coefficients for the highest feasible vault",
        description="Find the poly6 joint torques that maximise the vault height under the "
        "torque, power, joint-range and bar-window constraints (seed by a feedback tracker, "
        "then CMA-ES, then SLSQP). Writes DIR/result.json, torques.json, trajectory.csv, "
        "history.csv and a checkpoint; --resume continues a killed run.",
    )
    optimize.add_argument("job", metavar="JOB.toml", help="job file: [scenario], [optimizer], [bounds]")
    optimize.add_argument("--out", required=True, metavar="DIR", help="output directory")
    optimize.add_argument("--seed", type=int, help="override [optimizer] seed")
    optimize.add_argument("--workers", type=int, help="override [optimizer] workers (processes)")
    optimize.add_argument("--resume", action="store_true", help="continue from DIR/checkpoint.pkl")
    optimize.add_argument("--overwrite", action="store_true",
                          help="replace the run DIR already holds (its files are removed first)")
    optimize.add_argument(
        "--start", metavar="TORQUES.json",
        help="start the open-loop search from these torques instead of a feedback-tracker "
        "seed (a warm start, e.g. the optimum of a neighbouring sweep point)")
    optimize.add_argument("--quiet", action="store_true", help="no progress display")
    _add_output_switches(optimize)
    optimize.set_defaults(run=_run_optimize)

    robust = commands.add_parser(
        "robustness",
        help="the vault of given torques under signal-dependent motor noise, open loop "
        "and with feedback tracking",
        description="Simulate the vault of TORQUES.json (a run's torques.json) under the "
        "job's scenario and bounds many times, each joint's command multiplied by "
        "(1 + cv n(t)) (n: a standard normal noise, new for each vault), once open loop and "
        "once with PD feedback tracking the noise-free vault's shoulder and hip angles. "
        "Writes DIR/robustness.json (per mode: nominal height, the noisy heights' "
        "statistics, fractions feasible and within 5 cm) and DIR/robustness.csv (one row "
        "per vault).",
    )
    robust.add_argument("job", metavar="JOB.toml", help="the job whose vault it is")
    robust.add_argument("--torques", required=True, metavar="TORQUES.json",
                        help="poly6 controls (the run's torques.json)")
    robust.add_argument("--out", required=True, metavar="DIR", help="output directory")
    robust.add_argument("--vaults", type=int, default=100, metavar="N",
                        help="noisy vaults per mode (default 100)")
    robust.add_argument("--cv", type=float, default=0.02,
                        help="coefficient of variation of the motor noise (default 0.02)")
    robust.add_argument("--seed", type=int, default=1, help="seed of the noise (default 1)")
    robust.set_defaults(run=_run_robustness)

    sweep = commands.add_parser(
        "sweep",
        help="optimise every point x seed of a sensitivity analysis on a Dask cluster",
        description="Run a sweep file's base job at each value of its parameter (the take-off "
        "compensated to keep the energy balance), one optimisation per point and seed as a "
        "task on a Dask cluster: a local one sized to this machine, or --scheduler. Points "
        "far below a neighbour, or without a feasible seed, are optimised again from the "
        "neighbour's optimum. Writes DIR/runs/<parameter>=<value>/<run>/ (the optimize "
        "layout), DIR/summary.csv and DIR/summary.json; the same command again skips "
        "finished runs and continues interrupted ones.",
    )
    sweep.add_argument("sweep_file", metavar="SWEEP.toml",
                       help="sweep file: [sweep] job, parameter, values, seeds")
    sweep.add_argument("--out", required=True, metavar="DIR", help="sweep directory")
    sweep.add_argument("--values", type=_number_list, metavar="V1,V2,...",
                       help="run these values of the parameter instead of the file's")
    sweep.add_argument("--seeds", type=int, metavar="N", help="seeds per point instead of the file's")
    sweep.add_argument("--job", metavar="JOB.toml",
                       help="base job instead of the sweep file's (e.g. optimize/human.toml "
                       "over the same values)")
    sweep.add_argument("--scheduler", metavar="ADDRESS",
                       help="submit to the Dask scheduler at ADDRESS (e.g. tcp://host:8786) "
                       "instead of starting a local cluster")
    sweep.add_argument("--workers", type=int, metavar="N",
                       help="worker processes of the local cluster (default: one per core)")
    sweep.add_argument("--quiet", action="store_true", help="no progress display")
    sweep.set_defaults(run=_run_sweep)

    render = commands.add_parser(
        "render",
        help="render a run's vault to an MP4 video (headless, MUJOCO_GL=egl by default)",
        description="Replay RUN_DIR/trajectory.csv in the MuJoCo scene off-screen and write "
        "an H.264 MP4: the vaulter, the bent elastica pole, then (for a complete vault) the "
        "free flight after release over the bar to past the apex; the bar at the vault "
        "height within the job's bar window, a fixed camera that frames it all, and a panel "
        "with time, COM height and predicted apex.",
    )
    render.add_argument(
        "run_dir", metavar="RUN_DIR", help="run directory with result.json and trajectory.csv"
    )
    render.add_argument(
        "--out", required=True, metavar="NAME.mp4", help="video to write, e.g. renders/NAME.mp4"
    )
    render.add_argument("--fps", type=float, default=30.0, help="frames per second (default 30)")
    render.add_argument("--width", type=int, default=1280, help="frame width, px (default 1280)")
    render.add_argument("--height", type=int, default=720, help="frame height, px (default 720)")
    render.add_argument(
        "--slowmo",
        type=float,
        default=1.0,
        metavar="K",
        help="slow motion: the video runs K times slower than the vault (default 1)",
    )
    render.set_defaults(run=_run_render)

    plot = commands.add_parser(
        "plot",
        help="plot a run (torques, powers, energy, kinogram, convergence) or a sweep",
        description="Write PNG and SVG figures of a run: joint torques and powers with the "
        "bounds of the run's job (the thesis defaults for a run without one), energy "
        "components, a kinogram of vaulter and pole with the bar window, and the "
        "convergence history when RUN_DIR/history.csv exists. Of a sweep directory: the "
        "height against the parameter (every run, the strategy as colour), the torque and "
        "power profiles of each point's best run coloured by height, and the energy gain.",
    )
    plot.add_argument(
        "run_dir", metavar="RUN_DIR",
        help="run directory with result.json and trajectory.csv, or a sweep directory"
    )
    plot.add_argument("--out", metavar="DIR",
                      help="figure directory (default RUN_DIR/figures)")
    plot.set_defaults(run=_run_plot)

    validate = commands.add_parser(
        "validate",
        help="check the simulator against its independent references",
        description="Validation against independent references (docs/VALIDATION.md): the "
        "MuJoCo beam-chain pole against the elastica, and the thesis' TMT equations of "
        "motion against the MuJoCo model.",
    )
    checks = validate.add_subparsers(dest="check", required=True, metavar="check")
    beam = checks.add_parser(
        "beam-chain",
        help="beam-chain pole vs elastica: static convergence and dynamic vaults",
        description="Static chain vs elastica over chords 0.62-0.97 L and tip moments "
        "-150...600 N m for each link count, with the observed order of convergence; then "
        "the benchmark vault on a 32-link chain with light and realistic pole masses "
        "against the massless pole (about a minute). Exit status 1 if an acceptance "
        "criterion fails (32 links within 0.5 % of the elastica's force, second-order "
        "convergence, the light-pole vault within 2 cm and 0.02 s).",
    )
    beam.add_argument("--links", type=_link_counts, default=(8, 16, 32, 64), metavar="N,N,...",
                      help="link counts of the static study (default 8,16,32,64)")
    beam.add_argument("--json", action="store_true", help="print the report as one JSON object")
    beam.add_argument("--out", metavar="DIR",
                      help="also write DIR/beam_chain.json and DIR/beamchain_convergence.png")
    beam.set_defaults(run=_run_validate_beam_chain)
    tmt = checks.add_parser(
        "tmt",
        help="TMT equations of motion vs the MuJoCo model, with timings",
        description="The benchmark vault with the example torques integrated by the thesis' "
        "TMT equations (numpy) and by the MuJoCo model at 5 and 10 ms: hand positions, "
        "heights, wall times; and the thesis-style baseline (RK4 at 20 ms, fsolve). Exit "
        "status 1 if the hands differ by more than 1 mm.",
    )
    tmt.add_argument("--json", action="store_true", help="print the report as one JSON object")
    tmt.set_defaults(run=_run_validate_tmt)
    return parser


def _link_counts(text):
    try:
        links = tuple(int(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be comma-separated integers, got {text!r}"
        ) from None
    if min(links) < 2:
        raise argparse.ArgumentTypeError(f"every link count must be at least 2, got {text!r}")
    return links


def _number_list(text):
    try:
        return tuple(float(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be comma-separated numbers, got {text!r}") from None


def _run_validate_beam_chain(args) -> int:
    from mjvault.io import atomic, jsonio
    from mjvault.reference import validate

    out_dir = None
    if args.out is not None:
        try:
            out_dir = atomic.prepare_out_dir(args.out)
        except atomic.OutputError as exc:
            raise UsageError(f"--out: {exc}") from None
    from mjvault.viz.progress import Progress

    display = Progress(validate.validation_steps(args.links), label="validate beam-chain")
    told = [0]

    def progress(text):
        display.update(told[0], text, kind=text)
        told[0] += 1

    report = validate.validate_beam_chain(args.links, progress=progress)
    display.close("done")
    paths = ()
    if out_dir is not None:
        paths = atomic.write_files_atomically(out_dir, {"beam_chain.json": jsonio.dumps_json(report)})
        paths += (validate.write_convergence_plot(report, out_dir / "beamchain_convergence.png"),)
    if args.json:
        sys.stdout.write(jsonio.dumps_json(report))
    else:
        print(validate.format_beam_chain(report))
        for path in paths:
            print(f"wrote           {path}")
    passed = report["static_acceptance"]["passed"] and report["dynamic"]["acceptance"]["passed"]
    return 0 if passed else 1


def _run_validate_tmt(args) -> int:
    from mjvault.io import jsonio
    from mjvault.reference import validate

    report = validate.validate_tmt()
    if args.json:
        sys.stdout.write(jsonio.dumps_json(report))
    else:
        print(validate.format_tmt(report))
    return 0 if report["passed"] else 1


def _add_output_switches(parser):
    parser.add_argument("--render", action="store_true",
                        help="also render DIR/vault.mp4 (1280x720, 30 fps)")
    parser.add_argument("--plot", action="store_true", help="also write the figures to DIR/figures")


def _after_run(args, out_dir):
    """The --render / --plot switches: the same code as `mjvault render` and `plot`."""
    if args.plot:
        _run_plot(argparse.Namespace(run_dir=str(out_dir), out=None))
    if args.render:
        _run_render(argparse.Namespace(run_dir=str(out_dir), out=str(out_dir / "vault.mp4"),
                                       fps=30.0, width=1280, height=720, slowmo=1.0))


def _run_pole(args) -> int:
    _check_positive("--length", args.length)
    _check_positive("--stiffness", args.stiffness)
    _check_positive("--chord", args.chord)
    if args.chord > args.length:
        raise UsageError(
            f"--chord: must be at most --length ({args.length:g}), got {args.chord:g}"
        )
    if not math.isfinite(args.tip_moment):
        raise UsageError(f"--tip-moment: must be finite, got {args.tip_moment:g}")

    from mjvault.core.pole import elastica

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
        from mjvault.io.jsonio import dumps_json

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
        from mjvault.core.pole import elastica

        meaning = elastica.STATUS_MEANING.get(state.status, "no valid solution")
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
    from mjvault.core.scenario import BENCHMARK
    from mjvault.io import config, rundir

    try:
        # A job file is a scenario file too: its [optimizer] and [bounds] are validated
        # and ignored here.
        scenario = BENCHMARK if args.scenario is None else _load_job(args.scenario).scenario
    except config.ConfigError as exc:
        raise UsageError(str(exc)) from None
    torques = _load_torques(args.torques, scenario.actuators)
    _check_torque_range(args.torques, torques, scenario.max_time_s)
    _note_backend()

    from mjvault.core.sim.simulator import Simulator

    with _output_dir(args.out) as out_dir:
        sim = Simulator(scenario)
        result = sim.run(torques)
        check = sim.step_check(torques, result)
        paths = rundir.write_simulation(out_dir, scenario=scenario, torques=torques,
                                        result=result, step_check=check)
    ledger = result.ledger
    print(
        f"height          {result.height_m:.4f} m (apex x {result.apex_x_m:.4f} m)\n"
        f"release         {result.release_time_s:.4f} s, stop reason: {result.stop_reason}\n"
        f"energy          initial {ledger.initial_J:.2f} J, residual {ledger.residual_J:.3g} J\n"
        f"{_step_line(check)}\n"
        f"wrote           {', '.join(str(p) for p in paths)}"
    )
    _after_run(args, out_dir)
    return 0


def _run_robustness(args) -> int:
    from mjvault.io import config
    from mjvault.io.atomic import write_files_atomically
    from mjvault.io.jsonio import dumps_json

    try:
        job = _load_job(args.job)
    except config.ConfigError as exc:
        raise UsageError(str(exc)) from None
    if args.vaults < 1:
        raise UsageError(f"--vaults: must be at least 1, got {args.vaults}")
    if not (math.isfinite(args.cv) and 0.0 <= args.cv <= 1.0):
        raise UsageError(f"--cv: must be in [0, 1], got {args.cv}")
    if args.seed < 0:
        raise UsageError(f"--seed: must be ≥ 0, got {args.seed}")
    torques = _load_torques(args.torques, job.scenario.actuators)
    _check_torque_range(args.torques, torques, job.scenario.max_time_s)
    _note_backend()

    from mjvault.optimize import robustness

    def progress(done, total):
        if done == total or done % max(total // 10, 1) == 0:
            print(f"robustness {done}/{total} noisy vaults per mode", file=sys.stderr, flush=True)

    with _output_dir(args.out) as out_dir:
        result = robustness.trials(job, torques, vaults=args.vaults, cv=args.cv, seed=args.seed,
                                   progress=progress)
        summary = robustness.summary(result)
        record = {"cv": args.cv, "vaults": args.vaults, "seed": args.seed,
                  "noise_step_s": robustness.NOISE_STEP_S, "hold_m": robustness.HOLD_M,
                  "tracking_gains": robustness.TRACKING_GAINS,
                  "job": job.as_dict(), "torques": torques.to_json_dict(job.scenario.actuators),
                  "modes": summary}
        rows = ["mode,vault,height_m,feasible,max_violation,stop_reason"]
        for t in [*result["nominal"].values(), *result["trials"]]:
            rows.append(f"{t.mode},{t.index},{t.height_m!r},{int(t.feasible)},"
                        f"{t.max_violation!r},{t.stop_reason}")
        paths = write_files_atomically(out_dir, {"robustness.csv": "\n".join(rows) + "\n",
                                                 "robustness.json": dumps_json(record)})
    for mode, m in summary.items():
        print(f"{mode:<10} nominal {m['nominal_height_m']:.4f} m; noisy {m['height_mean_m']:.4f} "
              f"± {m['height_sd_m']:.4f} m (min {m['height_min_m']:.4f}); within "
              f"{robustness.HOLD_M * 100:g} cm {m['fraction_within_hold']:.0%}, feasible "
              f"{m['fraction_feasible']:.0%}")
    print(f"wrote      {', '.join(str(p) for p in paths)}")
    return 0


def _step_line(check) -> str:
    """The summary lines of a `StepCheck`: each criterion, whether it is met, and what to
    do where it is not."""
    from mjvault.core.sim.simulator import STEP_CHECK_HEIGHT_M, STEP_CHECK_LEDGER_FRACTION

    height_ok = abs(check.height_change_m) < STEP_CHECK_HEIGHT_M
    ledger_ok = check.residual_fraction <= STEP_CHECK_LEDGER_FRACTION
    lines = [(
        f"step check      height {check.height_change_m * 1e3:+.2f} mm at a quarter step "
        f"(under {STEP_CHECK_HEIGHT_M * 1e3:g} mm: {'met' if height_ok else 'NOT met'}); "
        f"ledger residual {check.residual_fraction:.3%} of the initial energy "
        f"(at most {STEP_CHECK_LEDGER_FRACTION:.1%}: {'met' if ledger_ok else 'NOT met'})"
    )]
    if not height_ok:
        lines.append("                the height depends on the step: run the scenario again with "
                     "a smaller timestep_s before trusting it")
    elif not ledger_ok:
        lines.append("                the height is converged; only the energy ledger misses: the "
                     "step integrates this vault's energy less closely than 0.1 % (a smaller "
                     "timestep_s closes it)")
    return "\n".join(lines)


def _load_job(path):
    from mjvault.optimize.job import load_job

    return load_job(path)


def _run_optimize(args) -> int:
    from mjvault.io import atomic, config, rundir

    try:
        job = _load_job(args.job)
    except config.ConfigError as exc:
        raise UsageError(str(exc)) from None
    overrides = {k: getattr(args, k) for k in ("seed", "workers") if getattr(args, k) is not None}
    try:
        if overrides:
            job = job.replace_settings(**overrides)
    except config.ConfigError as exc:  # only a value given on the command line
        raise UsageError(str(exc).replace("optimizer.seed", "--seed")
                         .replace("optimizer.workers", "--workers")) from None
    from mjvault.optimize.checkpoint import CHECKPOINT_FILE, CheckpointError
    from mjvault.optimize.search import optimize

    start = None
    if args.start is not None:
        try:
            start = _load_torques(args.start, job.scenario.actuators)
            _check_torque_range(args.start, start, job.scenario.max_time_s)
        except UsageError as exc:
            raise UsageError(f"--start: {exc}") from None
    if args.resume and args.overwrite:
        raise UsageError("--overwrite: cannot be given with --resume")
    if args.resume and not os.path.isfile(os.path.join(args.out, CHECKPOINT_FILE)):
        raise UsageError(f"--resume: {os.path.join(args.out, CHECKPOINT_FILE)}: no checkpoint to resume")
    held = rundir.run_files(args.out) if os.path.isdir(args.out) else []
    if held and not (args.resume or args.overwrite):
        raise UsageError(
            f"--out: {args.out} holds another run ({', '.join(p.name for p in held)}): add "
            f"--resume to continue its checkpoint, or --overwrite to replace it")
    try:
        out_dir = atomic.prepare_out_dir(args.out)
    except atomic.OutputError as exc:
        raise UsageError(f"--out: {exc}") from None
    if args.overwrite:
        rundir.remove_run(out_dir)

    from mjvault.viz.progress import Progress

    display = None

    def progress(status):
        nonlocal display
        if display is None:
            display = Progress(status.planned, label="optimize")
        display.total = max(display.total, float(status.planned))
        display.update(status.evaluations, status.line, kind=status.phase)

    try:
        result = optimize(job, out_dir=out_dir, resume=args.resume,
                          progress=None if args.quiet else progress, initial_torques=start)
    except CheckpointError as exc:
        raise UsageError(f"--resume: {exc}") from None
    finally:
        if display is not None:
            display.close()
    rundir.write_optimization(out_dir, job=job, result=result, start_torques=start)
    vault = result.vault
    from mjvault.optimize.constraints import FEASIBILITY_TOL

    status = "feasible" if result.feasible else "INFEASIBLE"
    print(
        f"height          {result.height_m:.4f} m ({status}: largest constraint violation "
        f"{result.max_violation:.2e} of its bound, feasible at most {FEASIBILITY_TOL:g})\n"
        f"release         {vault.release_time_s:.4f} s, apex x {vault.apex_x_m:.4f} m\n"
        f"{_step_line(result.step_check)}\n"
        f"evaluations     {result.evaluations} in {result.wall_s:.1f} s (seed {result.seed})\n"
        + (f"direct          {result.levels.text()}\n" if result.direct else "")
        + (f"searches        {_searches_line(result.searches)}\n" if result.searches else "")
        + f"wrote           {out_dir}/result.json, torques.json, trajectory.csv, history.csv"
    )
    _after_run(args, out_dir)
    return 0


def _searches_line(searches) -> str:
    """Each independent search's height (seed), the chosen one marked."""
    return ", ".join(f"{s.height_m:.4f} m{' (chosen)' if s.chosen else ''}"
                     f"{'' if s.feasible else ' infeasible'} (seed {s.seed})" for s in searches)


def _run_sweep(args) -> int:
    from mjvault.io import config
    from mjvault.io.sweepdir import SweepDirError
    from mjvault.sweep import run as sweep_run
    from mjvault.sweep.plan import load_sweep

    if args.workers is not None:
        if args.scheduler is not None:
            raise UsageError("--workers: cannot be given with --scheduler (the cluster's "
                             "workers are its own)")
        if args.workers < 1:
            raise UsageError(f"--workers: must be at least 1, got {args.workers}")
    try:
        sweep = load_sweep(args.sweep_file, values=args.values, seeds=args.seeds,
                           job_file=args.job)
        sweep_run.check_sweep_dir(sweep, args.out)
    except config.ConfigError as exc:
        raise UsageError(str(exc)) from None
    except SweepDirError as exc:
        raise UsageError(f"--out: {exc}") from None
    if args.scheduler is not None:  # reached now, so that a wrong address is bad input
        try:
            client = sweep_run.connect(args.scheduler)
        except (OSError, TimeoutError, ValueError) as exc:
            raise UsageError(f"--scheduler: cannot reach {args.scheduler} "
                             f"({type(exc).__name__}: {exc})") from None
        executor = sweep_run.LazyExecutor(lambda: client)
    else:
        # The local cluster starts only if a run is left to do.
        executor = sweep_run.LazyExecutor(lambda: sweep_run.local_client(args.workers))

    from mjvault.viz.progress import Progress

    display = None

    def progress(status):
        nonlocal display
        if display is None:
            display = Progress(status.tasks_total, label="sweep")
        display.total = max(display.total, float(status.tasks_total))
        display.update(status.tasks_done, status.line, kind=str(status.points_done))

    try:
        with _output_dir(args.out) as out_dir:
            report = sweep_run.run_sweep(sweep, out_dir, executor,
                                         progress=None if args.quiet else progress)
    finally:
        if display is not None:
            display.close()
        if executor.client is None and args.scheduler is not None:
            sweep_run.close(client)
        executor.shutdown()
    print(_sweep_table(report.summary))
    print(f"runs            {report.ran} optimised, {report.skipped} finished before, "
          f"{report.failed} failed\n"
          f"wrote           {out_dir}/summary.csv, summary.json, runs/")
    if report.failed:
        _error_line(f"{report.failed} runs failed (their failure.json says why); the same "
                    "command again tries them again")
        return 1
    return 0


def _sweep_table(summary) -> str:
    """One line per point: the best feasible height, the seeds' spread, the strategy."""
    header = f"{summary['parameter']:>18s}  best height  seeds feasible  spread  strategy"
    lines = [f"{header}      continued"]
    for p in summary["points"]:
        height = f"{p['best_height_m']:.4f} m" if p["feasible"] else "infeasible"
        spread = p["seed_spread"]
        spread = "" if spread is None or math.isnan(spread) else f"{spread:.1%}"
        continued = ("improved" if p["improved_by_continuation"] else "yes") \
            if p["continued"] else ""
        lines.append(f"{p['label']:>18s}  {height:>11s}  {p['seeds_feasible']:>5d} of "
                     f"{p['seeds_finished']:<6d}  {spread:>6s}  {p['best_strategy'] or '':<12s}  "
                     f"{continued}")
    return "\n".join(lines)


# `render_run` argument names -> command-line flags.
RENDER_FLAGS = {"out_path": "--out", "fps": "--fps", "width": "--width", "height": "--height",
                "slowmo": "--slowmo"}


def _run_render(args) -> int:
    from mjvault.io import atomic
    from mjvault.io.rundir import RunDirError
    from mjvault.viz.render import RenderArgumentError, RenderError, render_run

    try:
        report = render_run(args.run_dir, args.out, fps=args.fps, width=args.width,
                            height=args.height, slowmo=args.slowmo)
    except RenderArgumentError as exc:
        raise UsageError(f"{RENDER_FLAGS.get(exc.field, exc.field)}: {exc.message}") from None
    except atomic.OutputError as exc:
        raise UsageError(f"--out: {exc}") from None
    except (RunDirError, RenderError) as exc:
        raise UsageError(str(exc)) from None
    on_pole = report.seconds_of_vault - report.flight_s
    covered = (f"{on_pole:.3f} s on the pole + {report.flight_s:.3f} s of flight"
               if report.flight_s > 0 else f"{report.seconds_of_vault:.3f} s of vault")
    print(
        f"wrote           {report.path}\n"
        f"frames          {report.frames} ({covered}, "
        f"{args.fps:g} fps, slow motion x{args.slowmo:g})\n"
        f"render time     {report.wall_s:.1f} s"
    )
    return 0


def _run_plot(args) -> int:
    from mjvault.io import atomic, sweepdir
    from mjvault.io.rundir import RunDirError
    from mjvault.viz.plots import plot_run
    from mjvault.viz.sweepplots import plot_sweep

    try:
        if sweepdir.is_sweep_dir(args.run_dir):
            paths = plot_sweep(args.run_dir, args.out)
        else:
            paths = plot_run(args.run_dir, args.out)
    except (RunDirError, sweepdir.SweepDirError) as exc:
        raise UsageError(str(exc)) from None
    except atomic.OutputError as exc:
        # Without --out the figures go to RUN_DIR/figures: name what the user gave.
        raise UsageError(f"{'--out' if args.out is not None else 'RUN_DIR'}: {exc}") from None
    for path in paths:
        print(f"wrote           {path}")
    return 0


def _load_torques(path, actuators: str = "torque"):
    """TORQUES.json as `Poly6Torques` (or, of basis "free", as `free.NodeTorques`: an
    optimisation's free controls), refused if its units are not the controls of a
    vaulter with these actuators (torques, or a muscle vaulter's activations)."""
    from mjvault.core.controls import Poly6Torques, TorquesError, actuators_of
    from mjvault.optimize.free import NodeTorques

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
        if isinstance(data, dict) and data.get("basis") == "free":
            torques = NodeTorques.from_json_dict(data)
        else:
            torques = Poly6Torques.from_json_dict(data)
        kind = actuators_of(data)
    except TorquesError as exc:
        raise UsageError(f"{path}: {exc}") from None
    if kind != actuators:
        what = {"torque": "joint torques", "muscle": "a muscle vaulter's activations"}
        raise UsageError(f"{path}: units: these are {what[kind]}, but the job's vaulter "
                         f"(scenario.actuators = \"{actuators}\") takes {what[actuators]}")
    return torques


def _check_torque_range(path, torques, duration_s):
    """Refuse torque profiles beyond MAX_INPUT_TORQUE_NM within the vault's time."""
    from mjvault.core.controls import JOINTS

    for joint, largest in zip(JOINTS, torques.largest_torques_Nm(duration_s)):
        if not largest <= MAX_INPUT_TORQUE_NM:
            raise UsageError(
                f"{path}: coefficients.{joint}: the torque reaches {largest:.3g} N m within the "
                f"vault's {duration_s:g} s; at most {MAX_INPUT_TORQUE_NM:.0e} N m")


class _output_dir:
    """`--out` made ready before the work; if the work fails, the directories this
    created are removed again (while empty), so a failed run writes nothing."""

    def __init__(self, path, flag="--out"):
        from pathlib import Path

        from mjvault.io import atomic

        self.path = Path(path)
        self.created = []
        missing = self.path
        while not missing.exists() and missing != missing.parent:
            self.created.append(missing)
            missing = missing.parent
        try:
            self.dir = atomic.prepare_out_dir(self.path)
        except atomic.OutputError as exc:
            raise UsageError(f"{flag}: {exc}") from None

    def __enter__(self):
        return self.dir

    def __exit__(self, kind, exc, tb):
        if kind is not None:
            for directory in self.created:  # leaf first
                try:
                    directory.rmdir()
                except OSError:
                    break
        return False


def _note_backend():
    """One line on stderr when the pole-force callback runs in Python for want of a C
    compiler (the same results, about twice as slow)."""
    from mjvault.core.sim import poleforce

    if poleforce.enabled() and poleforce.backend() == "python":
        _error_line("note: no C compiler found ($CC, else cc): the pole-force callback runs in "
                    "Python, with the same results about twice as slowly; install one (Debian: "
                    "apt-get install gcc) for the compiled callback")


def _check_positive(flag, value):
    if not (math.isfinite(value) and value > 0):
        raise UsageError(f"{flag}: must be a positive finite number, got {value:g}")


def _error_line(message):
    # One line, whatever the message holds, so that scripts can read it.
    print(f"mjvault: {' '.join(message.split())}", file=sys.stderr)
