"""The command line: ``fwformation run``, ``fwformation check``, ``fwformation sweep`` and ``fwformation vehicle``.

Exit codes, the same for every command (``docs/cli.md``; :mod:`fwformation.errors`):
0 done (``check``: feasible; ``sweep``: every run recorded, failed runs
included), 1 infeasible (``check`` only), 2 invalid input (one line
``error: FILE: key: what is wrong``; nothing is run), 3 a fault during a run
(the rows up to then are written; a full disk included), 4 an internal
error (a bug; ``FWFORMATION_DEBUG=1`` for the traceback), 130 stopped by
SIGINT (Ctrl-C), 143 stopped by SIGTERM (likewise; a sweep keeps every
finished run and resumes on the next call), 141 the standard output's reader
went away (``| head``: nothing more is printed, and no error).

Everything printed from user data goes through
:func:`fwformation.config.userdata.printable` (no terminal escapes), and
Python warnings (numpy, matplotlib, Dask) go to the log as one line each
(shown with ``-v``), never raw to the terminal.

Heavy modules (numpy, matplotlib, jsbsim, dask) are imported inside the
commands, so ``fwformation --help`` starts fast.
"""

from __future__ import annotations

import argparse
import errno
import logging
import os
import sys

from fwformation.errors import (EXIT_INFEASIBLE, EXIT_INPUT, EXIT_INTERNAL, EXIT_OK, EXIT_SIGINT, EXIT_SIGPIPE,
                                FwformationError, InputError)

EXIT_INTERRUPTED = EXIT_SIGINT

log = logging.getLogger("fwformation")


class CliError(InputError):
    """An input problem reported as one line and exit code 2."""


class _Parser(argparse.ArgumentParser):
    """argparse with its errors as the one line every other input error is (exit 2, no usage block)."""

    def error(self, message):
        from fwformation.config.userdata import clip, printable

        print(f"error: {printable(clip(message, 300))} (see {self.prog} --help)", file=sys.stderr)
        raise SystemExit(EXIT_INPUT)


def _seed(text: str) -> int:
    """``--seed``: an integer from 0 to 2**63 - 1."""
    t = text.strip()
    if not (t.isdigit() and len(t) <= 19 and int(t) <= 2**63 - 1):
        raise argparse.ArgumentTypeError(f"must be an integer from 0 to 2**63 - 1, got {t[:30]!r}")
    return int(t)


def _scenario_mb(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not (v > 0 and v < 1e6):
        raise argparse.ArgumentTypeError(f"must be a positive number of megabytes, got {text[:30]!r}")
    return v


def _parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="fwformation",
        description="Roto-translation invariant formation flight of fixed-wing UAVs (He, Li, Wang, Geng) "
        "on kinematic and JSBSim 6-DOF backends.",
    )
    p.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)

    r = sub.add_parser("run", help="fly a scenario and write CSV, summary.json and plots")
    r.add_argument("scenario", help="a scenario YAML file, or the name of a bundled one (e.g. paper_5_helix)")
    r.add_argument("--backend", default="kinematic", help="kinematic (default), jsbsim (6-DOF), both (side by side, with comparison.csv), "
                   "or mavlink (external vehicles over --mavlink links, in real time)")
    r.add_argument("--out", metavar="DIR", help="output directory (default: out/<scenario name>)")
    r.add_argument("--duration", type=float, metavar="S", help="override the scenario's duration (s)")
    r.add_argument("--seed", type=_seed, metavar="N", help="override the scenario's seed (0 to 2**63 - 1)")
    r.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    r.add_argument("--allow-infeasible", action="store_true", help="run even when `check` finds a slot infeasible")
    r.add_argument("--progress", choices=("auto", "on", "off"), default="auto", help="progress bar on stderr (auto: when it is a terminal)")
    r.add_argument("--acmi", metavar="FILE", help="also write the trajectories as a Tacview ACMI 2.2 file")
    r.add_argument("--acmi-origin", metavar="LAT,LON,ALT", help="where the NED origin is for --acmi: degrees, degrees, metres MSL "
                   "(default 47.397742,8.545594,0: the simulation's own origin, on the sea-level ground; write --acmi-origin=-35.36,... for a southern latitude)")
    r.add_argument("--acmi-rate", type=float, default=10.0, metavar="HZ", help="frames per second in the ACMI file (default 10)")
    r.add_argument("--max-output", metavar="SIZE", help="refuse a run whose files are estimated above SIZE "
                   "(default 10G; decimal units: 500M, 10G, 2T)")
    r.add_argument("--max-memory", metavar="SIZE", help="refuse a run whose recording would keep more than SIZE in memory (default 2G)")
    r.add_argument("--max-scenario-mb", type=_scenario_mb, default=10.0, metavar="MB",
                   help="the largest scenario file read (default 10)")
    m = r.add_argument_group("MAVLink (fwformation/io/mavlink.py; loopback defaults, nothing broadcast)")
    m.add_argument("--mavlink", action="append", nargs="?", const="default", metavar="URL",
                   help="stream each agent's setpoints to a vehicle: one udpin:/udpout:/tcp:HOST:PORT per agent in agent order "
                   "(repeat), or one URL with --mavlink-stride; bare --mavlink: the profile's SITL ports (px4 udpin:127.0.0.1:14540+i, "
                   "ardupilot udpin:127.0.0.1:14550+10i). With --backend mavlink: the vehicles' links")
    m.add_argument("--mavlink-stride", type=int, metavar="K", help="vehicle i uses the --mavlink URL's port + K*i")
    m.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4",
                   help="px4: SET_ATTITUDE_TARGET attitude + thrust (mask 0x07); ardupilot: roll and pitch in q + thrust (mask 0x84, "
                   "ArduPlane's partial-attitude convention); see --mavlink-setpoint")
    m.add_argument("--mavlink-setpoint", choices=("attitude", "rates", "attitude-tecs"), default=None, metavar="FORM",
                   help="the setpoint form: attitude (default: q + our thrust), rates (px4 only: body rates + thrust, mask 0x80), "
                   "attitude-tecs (ardupilot only: q with a neutral-rudder yaw, thrust ignored, mask 0x47, airspeed by DO_CHANGE_SPEED)")
    m.add_argument("--mavlink-signing-key", metavar="FILE",
                   help="sign every message we send with this 32-byte MAVLink 2 secret (32 raw bytes or 64 hex digits); with "
                   "--mavlink-takeover or --sitl the vehicle is set up with it (SETUP_SIGNING) before it is armed")
    m.add_argument("--mavlink-clock", choices=("vehicle", "wall"), default="vehicle",
                   help="--backend mavlink: run the loop on the vehicles' clock (their time_boot_ms; default) or the wall clock")
    m.add_argument("--sitl", nargs="?", const="env", metavar="PATH",
                   help="--backend mavlink: start one SITL instance per agent (the ArduPlane binary, or PX4's bin/px4; bare: "
                   "$FWFORMATION_ARDUPLANE / $FWFORMATION_PX4), take them off and hand them over, stop them at the end")
    m.add_argument("--sitl-speedup", type=float, metavar="K", help="run the SITL instances K times faster than real time (default 1)")
    m.add_argument("--sitl-defaults", metavar="FILE", help="ArduPlane: the parameter defaults file (default: plane.parm beside the "
                   "binary); PX4: extra 'NAME VALUE' parameter lines")
    m.add_argument("--mavlink-rate", type=float, default=None, metavar="HZ",
                   help="setpoints per second per vehicle, in the vehicles' time (default 50 or the control rate 1/dt, the lower; at most 1/dt)")
    m.add_argument("--mavlink-sysid", metavar="IDS", help="system ids: one per vehicle (2,3,4) or the first (2 -> 2,3,4); "
                   "default: adopted from each link's autopilot HEARTBEAT, else 1+i")
    m.add_argument("--mavlink-timeout", type=float, default=10.0, metavar="S",
                   help="how long to wait for the vehicles' HEARTBEAT and telemetry before giving up (default 10; 3 at most for adopting ids)")
    m.add_argument("--mavlink-position", choices=("local", "global"), default="local",
                   help="--backend mavlink: positions from LOCAL_POSITION_NED (about the shared origin) or GLOBAL_POSITION_INT (default local)")
    m.add_argument("--mavlink-takeover", action="store_true",
                   help="after 1 s of setpoints switch each autopilot to OFFBOARD (px4) / GUIDED (ardupilot), arming only if disarmed")
    m.add_argument("--realtime", action="store_true", help="pace the simulation to the wall clock (implied by --backend mavlink)")

    c = sub.add_parser("check", help="feasibility of every slot: Theorem 1/Corollary 1 and Theorem 2, exact speeds and rates")
    c.add_argument("scenario", help="a scenario YAML file, or the name of a bundled one")
    c.add_argument("--json", action="store_true", help="print the report as JSON")
    c.add_argument("--duration", type=float, metavar="S", help="override the scenario's duration (s)")
    c.add_argument("--max-scenario-mb", type=_scenario_mb, default=10.0, metavar="MB",
                   help="the largest scenario file read (default 10)")
    c.add_argument("--backend", default="kinematic", choices=("kinematic", "jsbsim"),
                   help="jsbsim: also check the reference against each airframe's envelope (speed, load factor, bank, climb)")

    from fwformation.cli.vehicle import add_parser as _vehicle_parser  # light: its heavy imports are inside cmd_vehicle

    _vehicle_parser(sub)
    from fwformation.cli.tune import add_parser as _tune_parser  # light, likewise

    _tune_parser(sub)

    w = sub.add_parser(
        "sweep",
        help="many runs on Dask: the cartesian product of --set values times seeds, resumable",
        description="Run the cartesian product of the --set values times the seeds, each run as `fwformation run` "
        "does it, on a local Dask cluster (or an existing scheduler). Results go to DIR/runs/<hash>.json as they "
        "finish; rerunning the same command skips the runs already there. Writes DIR/sweep.csv, DIR/sweep.json "
        "and box/CDF figures of each run's worst-follower RMS position error.",
    )
    w.add_argument("scenario", help="a scenario YAML file, or the name of a bundled one")
    w.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=V1,V2,...",
                   help="a scenario key (dotted YAML path, list indices allowed: agents[1].offset[0]) and its values; repeatable")
    w.add_argument("--seeds", type=int, default=1, metavar="N", help="seeds per parameter combination (default 1)")
    w.add_argument("--first-seed", type=int, default=0, metavar="K", help="the seeds are K..K+N-1 (default 0)")
    w.add_argument("--backend", default="kinematic", help="kinematic (default)")
    w.add_argument("--duration", type=float, metavar="S", help="override the scenario's duration (s) in every run")
    w.add_argument("--out", metavar="DIR", help="sweep directory (default: out/sweep-<scenario name>)")
    w.add_argument("--workers", type=int, metavar="N", help="local Dask worker processes (default: the number of cores)")
    w.add_argument("--scheduler", metavar="ADDRESS", help="use a running Dask scheduler, e.g. tcp://HOST:8786 "
                   "(its workers need the same fwformation installed)")
    w.add_argument("--allow-infeasible", action="store_true", help="run combinations that `check` finds infeasible")
    w.add_argument("--retry-errors", action="store_true", help="redo runs recorded as errors (crashes, lost workers)")
    w.add_argument("--acmi", action="store_true", help="also write DIR/acmi/<run>.acmi (Tacview) for every run")
    w.add_argument("--acmi-origin", metavar="LAT,LON,ALT", help="NED origin for --acmi (default 47.397742,8.545594,0)")
    w.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    w.add_argument("--dry-run", action="store_true", help="validate and print the plan, run nothing")
    w.add_argument("--progress", choices=("auto", "on", "off"), default="auto", help="progress bar over runs on stderr (auto: when it is a terminal)")
    w.add_argument("--max-memory", metavar="SIZE", help="refuse a sweep whose longest run would keep more than SIZE in memory (default 2G)")
    w.add_argument("--max-scenario-mb", type=_scenario_mb, default=10.0, metavar="MB",
                   help="the largest scenario file read (default 10)")
    return p


def _load(arg: str, duration=None, seed=None, max_mb: float = 10.0):
    """The scenario of ``arg`` with the ``--duration``/``--seed`` overrides, validated as the file is."""
    from fwformation.config.scenario import ScenarioError, load_scenario, resolve_scenario_path, steps_problem

    path = resolve_scenario_path(arg)
    try:
        scn = load_scenario(path, int(max_mb * 1e6))
        if duration is not None:
            scn = scn.with_duration(duration)
            problem = steps_problem(scn.duration_s, scn.dt_s)
            if problem:
                raise ScenarioError(str(path), problem[0], f"with --duration {duration:g}: {problem[1]}")
        if seed is not None:
            scn = scn.with_seed(seed)
    except ScenarioError as exc:
        raise CliError(str(exc)) from None
    return scn


def cmd_check(args) -> int:
    """``fwformation check``: print the feasibility report of a scenario (text or ``--json``); returns the exit code (0 feasible, 1 infeasible, 2 invalid input)."""
    import json

    from fwformation.formation.ideal import check_scenario

    scn = _load(args.scenario, args.duration, max_mb=args.max_scenario_mb)
    rep = check_scenario(scn)
    if args.backend == "jsbsim":
        from fwformation.backends.jsbsim.airframe import envelope_report

        _check_jsbsim_inputs(scn)
        rep = envelope_report(scn, rep)
    if args.json:
        print(json.dumps(rep.to_dict(), indent=2))
        return EXIT_OK if rep.feasible else EXIT_INFEASIBLE
    kind = "RTI (constant reference twist)" if rep.rti else "P-RTI (time-varying reference twist: R_bar(t))"
    from fwformation.config.userdata import printable

    print(printable(f"scenario {scn.name} ({scn.source}): {scn.dag.n} agents, {len(scn.dag.levels)} levels, {kind}"))
    gust_text = _gust_text(scn) if args.backend == "jsbsim" else (lambda margin: "")
    print(f"{'agent':<8}{'parents':<12}{'|p_bar| m':>10}{'c2 m':>9}{'Thm2':>6}{'v_req m/s':>16}{'|w|_req':>9}  limits")
    for a in rep.agents:
        c2 = "-" if a.c2_m is None else ("inf" if a.c2_m == float("inf") else f"{a.c2_m:.2f}")
        t2 = "-" if a.theorem2_ok is None else ("ok" if a.theorem2_ok else "no")
        lim = "-" if a.limits is None else f"|w|<={a.limits[0]:g}, v in [{a.limits[1]:g}, {a.limits[2]:g}]"
        vr = f"{a.v_required_mps[0]:.2f}..{a.v_required_mps[1]:.2f}"
        print(f"{a.id:<8}{','.join(a.parents) or '(root)':<12}{a.offset_norm_m:>10.2f}{c2:>9}{t2:>6}{vr:>16}{a.omega_required_radps:>9.3f}  {lim}")
        if a.theorem2_note:
            print(f"    note: {a.theorem2_note}")
        if a.envelope_limits:
            el = a.envelope_limits
            print(f"    6-DOF controller limits (airframe envelope): |w|<={el[0]:.3g}, v in [{el[1]:g}, {el[2]:g}]")
        if a.climb_margin_mps is not None or a.descent_margin_mps is not None:
            cm, dm = a.climb_margin_mps, a.descent_margin_mps
            print("    6-DOF power margins (least over the run): climb " + ("-" if cm is None else f"{cm:.2f} m/s" + gust_text(cm))
                  + ", descent " + ("-" if dm is None else f"{dm:.2f} m/s" + gust_text(dm)))
        for warn in a.warnings:
            print(f"    WARNING: {warn}")
        for prob in a.problems:
            print(f"    INFEASIBLE: {prob}")
    if rep.feasible:
        thin = sum(len(a.warnings) for a in rep.agents)
        print("feasible: every slot's exact speed and turn-rate needs are within its limits"
              + (f" ({thin} thin margin{'s' if thin != 1 else ''}: see WARNING)" if thin else ""))
        return EXIT_OK
    print("infeasible")
    return EXIT_INFEASIBLE


def _gust_text(scn):
    """For ``check --backend jsbsim``: in turbulence, print a line naming the vertical gusts' RMS ``sigma_w`` and
    return the text that gives a margin (m/s) in its units, ``" (1.12 sigma_w)"``; in calm air, print nothing and
    return an empty text."""
    from fwformation.backends.atmosphere import scenario_turbulence

    params, h = scenario_turbulence(scn)
    if params is None:
        return lambda margin: ""
    sw = params.sigma_w_mps
    print(f"turbulence: {scn.environment.turbulence}, vertical gusts' RMS sigma_w {sw:.2f} m/s at the reference's "
          f"mean altitude {h:.0f} m (the power margins below in its units)")
    return lambda margin: f" ({margin / sw:.2f} sigma_w)"


def _check_jsbsim_inputs(scn) -> None:
    """The JSBSim backend's own input checks: the FDM rate and the airframes (exit 2)."""
    from fwformation.backends.jsbsim.airframe import AirframeError, find_airframe
    from fwformation.backends.jsbsim.backend import check_fdm_rate

    try:
        check_fdm_rate(scn)
    except ValueError as exc:
        line = f" (line {scn.backend.fdm_hz_line})" if scn.backend.fdm_hz_line else ""
        raise CliError(f"{scn.source}: backend.fdm_hz: {exc}{line}") from None
    names = {("backend.aircraft", scn.backend.aircraft)}
    names |= {(f"agents[{k}].aircraft", a.aircraft) for k, a in enumerate(scn.agents) if a.aircraft}
    from fwformation.backends.jsbsim.airframe import load_fdm

    loaded = set()
    for key, name in sorted(names):
        try:
            af = find_airframe(name)
            if name not in loaded:  # JSBSim loads it once here (~20 ms): a model it cannot load is an input error
                loaded.add(name)
                load_fdm(af, 1.0 / scn.backend.fdm_hz)
        except AirframeError as exc:
            raise CliError(f"{scn.source}: {key}: {exc}") from None


def cmd_run(args) -> int:
    """``fwformation run``: :func:`fwformation.cli.run.cmd_run` with this module's input checks."""
    from fwformation.cli.run import cmd_run as run

    def load(arg, duration, seed):
        return _load(arg, duration, seed, args.max_scenario_mb)

    return run(args, load, _check_jsbsim_inputs, _acmi_options, _mavlink_session)


def _mavlink_session(args, scn, names):
    """The MAVLink links of `run` (validated and opened), or None; input problems exit 2."""
    from fwformation.cli.mavlink_setup import setup
    from fwformation.errors import AirframeError, MavlinkError

    try:
        sess = setup(args, scn, names)
    except (MavlinkError, AirframeError) as exc:
        raise CliError(str(exc)) from None
    fleet = (sess.backend_options or {}).get("fleet") if sess is not None else None
    if fleet is not None:  # the take-over, line by line
        fleet.report = lambda line: print(line, file=sys.stderr, flush=True)
    return sess


def _acmi_options(args):
    """The ACMI origin of --acmi-origin (or the default); a bad value is an input error."""
    from fwformation.io.acmi import DEFAULT_ORIGIN, parse_origin

    rate = getattr(args, "acmi_rate", 10.0)
    if not (1e-3 <= rate <= 1e6):
        raise CliError(f"--acmi-rate: must be from 0.001 to 1e6 frames per second, got {rate:g}")
    if args.acmi_origin is None:
        return DEFAULT_ORIGIN
    try:
        return parse_origin(args.acmi_origin)
    except ValueError as exc:
        raise CliError(f"--acmi-origin: {exc}") from None


def cmd_sweep(args) -> int:
    """``fwformation sweep``: plan, run (on Dask) and summarise a parameter sweep; returns 0 (a faulted run is a row of the summary), raises CliError on invalid arguments (exit 2)."""
    import time
    from pathlib import Path

    from fwformation.backends import SIM_BACKENDS as BACKENDS
    from fwformation.config.scenario import ScenarioError, resolve_scenario_path
    from fwformation.analysis.sweep import (SweepError, bounds_text, make_plan, pending_runs, quantile_text, run_tasks,
                                            write_outputs)

    t0 = time.perf_counter()
    if args.backend not in BACKENDS:
        raise CliError(f"--backend: unknown backend {args.backend!r} (available: {', '.join(BACKENDS)})")
    if args.seeds < 1:
        raise CliError(f"--seeds: must be >= 1, got {args.seeds}")
    if args.first_seed < 0:
        raise CliError(f"--first-seed: must be >= 0, got {args.first_seed}")
    if args.workers is not None and args.workers < 1:
        raise CliError(f"--workers: must be >= 1, got {args.workers}")
    if args.workers is not None and args.scheduler:
        raise CliError("--workers: applies to the local cluster only, not with --scheduler (the scheduler has its workers)")
    if args.scheduler:
        from fwformation.analysis.sweep import check_scheduler_address

        try:
            check_scheduler_address(args.scheduler)
        except SweepError as exc:
            raise CliError(str(exc)) from None
    if args.duration is not None and not (args.duration > 0 and args.duration < float("inf")):
        raise CliError(f"--duration: must be a positive number of seconds, got {args.duration:g}")
    acmi = {"origin": _acmi_options(args), "rate_hz": 10.0} if args.acmi else None
    path = resolve_scenario_path(args.scenario)
    try:
        plan = make_plan(path, args.sets, range(args.first_seed, args.first_seed + args.seeds), duration=args.duration,
                         backend=args.backend, allow_infeasible=args.allow_infeasible, acmi=acmi,
                         max_bytes=int(args.max_scenario_mb * 1e6))
    except (ScenarioError, SweepError) as exc:
        raise CliError(str(exc)) from None
    if plan.backend == "jsbsim":  # the backend's own input checks, as `run` makes them, once per combination
        from fwformation.config.scenario import parse_scenario

        seen = set()
        for r in plan.runs:
            combo = tuple(r.params.items())
            if combo not in seen:
                seen.add(combo)
                try:
                    _check_jsbsim_inputs(parse_scenario(r.data, plan.file))
                except CliError as exc:
                    raise CliError(f"{exc} (with {', '.join(f'--set {k}={v}' for k, v in combo)})" if combo else str(exc)) from None
    from fwformation.config.userdata import path_component
    from fwformation.io.budget import DEFAULT_MAX_MEMORY, check_budget, estimate_run, parse_size

    max_memory = parse_size(args.max_memory, "--max-memory") if args.max_memory else DEFAULT_MAX_MEMORY
    if plan.runs:  # the memory of the longest run in a worker (no CSV: the metrics and an ACMI are streamed)
        from fwformation.config.scenario import parse_scenario

        longest = max(plan.runs, key=lambda r: float(r.data.get("duration", 0)) / float(r.data.get("dt", 1)))
        est = estimate_run(parse_scenario(longest.data, plan.file), {plan.backend: 0}, plots=False)
        est.disk = 0.0
        check_budget(est, float("inf"), max_memory)
    out = Path(args.out).expanduser() if args.out else Path("out") / f"sweep-{path_component(plan.name)}"
    todo = pending_runs(plan, out, retry_errors=args.retry_errors) if out.is_dir() else list(plan.runs)
    n_done = len(plan.runs) - len(todo)
    from fwformation.config.userdata import printable

    print(printable(f"sweep {plan.name}: {len(plan.runs)} run{'s' if len(plan.runs) != 1 else ''} ({plan.describe()}), {plan.duration_s:g} s each on {plan.backend}; "
          f"{n_done} already in {out}/runs, {len(todo)} new run{'s' if len(todo) != 1 else ''}"))
    if args.dry_run:
        return EXIT_OK
    from fwformation.io.rundir import open_run_dir

    lock = open_run_dir(out)  # held until the sweep ends: one sweep writes a directory at a time
    try:
        stale = out / "sweep.json"
        if stale.exists() and todo:
            stale.unlink()
        code = EXIT_OK
        where = None
        if todo:
            import distributed  # noqa: F401 - configures its loggers on import; quiet them unless -vv

            from fwformation.analysis.sweep import dask_client
            from fwformation.cli.progress import progress_bar

            logging.getLogger("distributed").setLevel(logging.INFO if args.verbose >= 2 else logging.WARNING)
            bar = progress_bar(len(todo), args.progress, unit="run")
            try:
                cluster = dask_client(args.workers, args.scheduler)
                with cluster as client:
                    where = client
                    print(f"running {len(todo)} on {cluster.description}", flush=True)
                    run_tasks([r.task(plan) for r in todo], out, client, progress=bar.update if bar else None)
            except SweepError as exc:
                raise CliError(str(exc)) from None
            except KeyboardInterrupt as exc:
                code = 128 + int(getattr(exc, "signum", 0) or 2)
                print(f"{getattr(exc, 'message', 'interrupted')}: finished runs are kept; the same command resumes the sweep",
                      file=sys.stderr)
            except OSError as exc:
                if where is None:
                    raise CliError(f"--scheduler: cannot reach the Dask scheduler {args.scheduler}: {exc}" if args.scheduler
                                   else f"cannot start the local Dask cluster: {exc}") from None
                raise
            finally:
                if bar:
                    bar.close()
        wall = time.perf_counter() - t0
        summary = write_outputs(plan, out, plots=not args.no_plots,
                                extra={"new_runs": len(todo), "reused_runs": n_done, "wall_s": round(wall, 3),
                                       "executor": (args.scheduler or f"local:{args.workers or os.cpu_count()}") if todo else None})
        c = summary["counts"]
        print(f"{summary['recorded_runs']}/{len(plan.runs)} runs recorded: {c['ok']} ok, {c['fault']} fault, "
              f"{c['infeasible']} infeasible, {c['error']} error; {len(todo)} new in {wall:.1f} s")
        for key, per in summary["by_parameter"].items():
            for val, st in per.items():
                print(f"  {key}={val}: worst-follower RMS median {quantile_text(st['median_worst_rms_m'])} m, "
                      f"p90 {quantile_text(st['p90_worst_rms_m'])} m {bounds_text(st)} ({st['ok']}/{st['runs']} ok)")
        if not summary["by_parameter"]:
            st = summary["worst_rms_m"]
            print(f"  worst-follower RMS median {quantile_text(st['median_worst_rms_m'])} m, p90 {quantile_text(st['p90_worst_rms_m'])} m "
                  f"{bounds_text(st)} ({st['ok']}/{st['runs']} ok)")
        print(printable(f"outputs: {out}/ ({', '.join(sorted(p.name for p in out.iterdir() if not p.name.startswith('.')))})"))
    finally:
        lock.release()
    return code


def _log_warning(message, category, filename, lineno, file=None, line=None):
    """Python warnings (numpy, matplotlib, Dask, ...) as one log line each (shown with -v), never raw."""
    from fwformation.config.userdata import clip, printable

    text = printable(clip(str(message).strip().splitlines()[0] if str(message).strip() else "", 200))
    logging.getLogger("fwformation.warnings").info("%s: %s (%s:%d)", category.__name__, text, os.path.basename(filename), lineno)


def main(argv=None) -> int:
    """Run the command line; returns the exit code (see the module docstring)."""
    import warnings

    from fwformation.sim import stops

    restore = stops.install()
    shown = warnings.showwarning
    warnings.showwarning = _log_warning
    try:
        return _main(argv)
    finally:
        warnings.showwarning = shown
        restore()


def _main(argv=None) -> int:
    from fwformation.config.userdata import printable
    from fwformation.sim import stops

    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:
        return int(exc.code) if isinstance(exc.code, int) else EXIT_INPUT
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s: %(name)s: %(message)s", stream=sys.stderr)
    try:
        if args.command == "check":
            return cmd_check(args)
        if args.command == "sweep":
            return cmd_sweep(args)
        if args.command == "tune":
            from fwformation.cli.tune import cmd_tune

            return cmd_tune(args)
        if args.command == "vehicle":
            from fwformation.cli.vehicle import cmd_vehicle

            return cmd_vehicle(args)
        return cmd_run(args)
    except InputError as exc:
        print(f"error: {printable(exc)}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt as exc:
        sig = getattr(exc, "signum", None) or stops.received()
        print(printable(getattr(exc, "message", "interrupted")), file=sys.stderr)
        return 128 + int(sig) if sig else EXIT_INTERRUPTED
    except FwformationError as exc:
        print(f"error: {printable(exc)}", file=sys.stderr)
        return getattr(exc, "exit_code", EXIT_INTERNAL)
    except BrokenPipeError:
        # the reader of the standard output went away (`| head`): it had what it wanted; no message, and the
        # interpreter's own flush at exit pointed at /dev/null so that it does not raise again (the recipe of
        # Python's signal module documentation, "Note on SIGPIPE")
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError, AttributeError):  # a stdout without a file descriptor (captured)
            pass
        return EXIT_SIGPIPE
    except Exception as exc:  # an internal failure: one line, the traceback on request
        if isinstance(exc, OSError) and exc.errno == errno.ENAMETOOLONG:  # a path given on the command line
            where = f"{printable(exc.filename)}: " if exc.filename else ""
            print(f"error: {where}{exc.strerror}", file=sys.stderr)
            return EXIT_INPUT
        if os.environ.get("FWFORMATION_DEBUG"):
            raise
        print(f"error: internal failure: {type(exc).__name__}: {printable(exc)} (set FWFORMATION_DEBUG=1 for the traceback)",
              file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
