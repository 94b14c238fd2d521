"""``fwformation run``: checks, the run directory, the streamed recordings, the summary last.

The order, so that the outputs never describe something that did not happen:

1. every input is checked before anything is written: the scenario and the
   overrides, the backends' own inputs, feasibility, ``--acmi`` (a writable
   file that is not one of the run's outputs), the size estimate against
   ``--max-output``/``--max-memory`` (:mod:`fwformation.io.budget`) and the
   MAVLink links;
2. the output directory is locked (a second run into it exits 2 naming the
   holder) and an earlier run's files are removed, ``summary.json`` first
   (:mod:`fwformation.io.rundir`); the space ``summary.json`` needs is
   reserved, so that it can be written after a disk fills;
3. each backend's run streams its rows to ``<backend>.csv``, the metrics, a
   bounded copy for the figures and the ACMI file as it goes
   (:class:`fwformation.sim.recorder.Recorder`);
4. whatever ends the command (the end, a fault, a full disk, Ctrl-C or
   SIGTERM at any moment) every recorded row is in the CSV, and
   ``summary.json`` is written last saying so (``status`` ok | fault |
   interrupted, top level and per backend).
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

from fwformation.errors import EXIT_FAULT, EXIT_OK, InputError, OutputError

__all__ = ["cmd_run"]

log = logging.getLogger("fwformation")


def _say(text: str, err: bool = False) -> None:
    from fwformation.config.userdata import printable

    print(printable(text), file=sys.stderr if err else sys.stdout, flush=err)


def _cell(x, spec: str) -> str:
    """A table cell: the number formatted, or '-' where there is none (nothing recorded, never below 1 m)."""
    return "-" if x is None else format(x, spec)


def _extra_columns(names) -> dict:
    """Extra CSV columns per backend (for the size estimate)."""
    out = {}
    for name in names:
        if name == "jsbsim":
            from fwformation.backends.jsbsim.backend import EXTRA_COLUMNS
        elif name == "mavlink":
            from fwformation.backends.mavlink import EXTRA_COLUMNS
        else:
            EXTRA_COLUMNS = ()
        out[name] = len(EXTRA_COLUMNS)
    return out


class _Run:
    """One ``fwformation run``: its directory, its recorders, its summary (see the module docstring)."""

    def __init__(self, args, scn, rep, names, mav, rundir, acmi, origin, reservation, first=None):
        self.args, self.scn, self.names, self.mav, self.dir = args, scn, names, mav, rundir
        self.first = first  # the first backend, its MAVLink links already made (before the directory was touched)
        self.acmi, self.origin, self.reservation = acmi, origin, reservation
        self.summary = {"scenario": scn.name, "source": str(scn.source), "duration_s": scn.duration_s, "dt_s": scn.dt_s,
                        "seed": scn.seed, "feasible": rep.feasible, "status": "ok", "backends": {}}
        self.thin = {}  # backend -> the bounded recording for the figures
        self.code = EXIT_OK
        self.stopped = None  # the Interrupted that stopped the command
        self.output_failure = None
        self.current = None  # (name, recorder, metrics) of the run in progress
        self.error = None  # what stopped the command when it was not a signal (a later input error, a bug)

    # ------------------------------------------------------------------ flying
    def fly(self) -> None:
        from fwformation.backends import get_backend
        from fwformation.io.report import CsvSink
        from fwformation.sim.loop import simulate
        from fwformation.sim.recorder import AppendFile, MetricsSink, Recorder, ThinSink

        args, scn, mav = self.args, self.scn, self.mav
        for i, name in enumerate(self.names):
            if i == 0 and self.first is not None:
                backend = self.first
            else:
                backend = get_backend(name, **mav.backend_options) if name == "mavlink" else get_backend(name)
                if mav is not None:
                    _mavlink_connect(mav, backend, scn)
            metrics = MetricsSink()
            sinks = [CsvSink(self.dir.path / f"{name}.csv"), metrics]
            thin = ThinSink() if not args.no_plots else None
            if thin is not None:
                sinks.append(thin)
            if self.acmi is not None and i == 0:
                from fwformation.io.acmi import AcmiSink

                sinks.append(AcmiSink(AppendFile(self.acmi), origin=self.origin, rate_hz=args.acmi_rate, title=scn.name))
            recorder = Recorder(sinks)
            self.current = (name, recorder, metrics, thin)
            from fwformation.cli.progress import progress_bar

            bar = progress_bar(scn.n_steps, args.progress)
            try:
                rec = simulate(scn, backend, progress=bar.update if bar else None,
                               on_step=mav.on_step if mav is not None and name != "mavlink" else None, recorder=recorder)
            finally:
                if bar:
                    bar.close()
                if mav is not None:
                    self.summary["mavlink"] = mav.finish(self.dir.path)
                    if "csv" in self.summary["mavlink"]:
                        self.dir.wrote("setpoints.csv")
            self._done(name, recorder, metrics, thin, info=rec.info, knowledge=getattr(rec, "knowledge", None))
            if recorder.end.status == "interrupted":
                break
        self._after()

    def _done(self, name, recorder, metrics, thin, info=None, knowledge=None) -> None:
        """Enter a finished backend run into the summary (once)."""
        from fwformation.io.report import summary_entry
        from fwformation.sim.types import Recording

        if name in self.summary["backends"]:
            self.current = None
            return
        e = recorder.end
        status = Recording(backend=name, ids=(), root=0, t=None, g=None, cmd=None, active=None, pos_err_m=None,
                           att_err_rad=None, extras={}, status=e.status, message=e.message, fault_agent=e.fault_agent,
                           fault_time_s=e.fault_time_s, wall_s=e.wall_s, info=info or {}, knowledge=knowledge)
        if metrics.meta is None:  # nothing was opened (the backend never started)
            self.current = None
            return
        if (self.dir.path / f"{name}.csv").is_file():
            self.dir.wrote(f"{name}.csv")
        if thin is not None and metrics.rows:
            self.thin[name] = thin.recording(e)
            self.thin[name].knowledge = knowledge  # links.png, estimates.png (their columns are in the copy's extras)
        if recorder.failure is not None:
            self.output_failure = recorder.failure
        self.summary["backends"][name] = summary_entry(status, f"{name}.csv", metrics)
        if info and "leader_air" in info:  # the reference rode the air (fwformation.sim.airmass): by how much
            self.summary["backends"][name]["leader_air"] = info["leader_air"]
        self.current = None
        if e.status == "fault":
            self.code = EXIT_FAULT
            where = f" ({e.fault_agent})" if e.fault_agent else ""
            if recorder.failure is not None:
                _say(f"fault: {name} run ended at t = {e.fault_time_s:.2f} s: {e.message}; {name}.csv holds the "
                     f"{metrics.rows * len(metrics.meta.ids)} rows that fit (t <= {metrics.t_last or 0.0:.2f} s)", err=True)
            else:
                _say(f"fault: {name} run ended at t = {e.fault_time_s:.2f} s: {e.message}{where}", err=True)
        elif e.status == "interrupted":
            _say(f"interrupted: {name} run stopped at t = {e.fault_time_s:.2f} s ({e.message}); every row up to then "
                 "is written", err=True)

    def _after(self) -> None:
        """The comparison and the figures (skipped once the command is stopping or the disk is full)."""
        if self.stopped is not None or self.output_failure is not None:
            return
        b = self.summary["backends"]
        if len(b) == 2 and all(v["status"] != "interrupted" for v in b.values()):
            from fwformation.io.report import write_comparison

            try:
                self.summary["comparison"] = write_comparison(self.summary, self.dir.path / "comparison.csv")
                self.dir.wrote("comparison.csv")
            except OutputError as exc:
                self.output_failure = exc
                return
        recs = self.thin
        if not self.args.no_plots and recs and len(recs) == len(b) and all(r.n_rows > 1 for r in recs.values()) \
                and all(v["status"] != "interrupted" for v in b.values()):
            from fwformation.analysis.plots import plot_runs

            try:
                written = plot_runs(self.scn, recs, self.dir.path)
            except OSError as exc:
                self.output_failure = OutputError(self.dir.path, f"cannot write the figures: {exc.strerror or exc}")
                return
            self.summary["plots"] = [p.name for p in written]
            if "jsbsim" in recs and self.scn.environment.turbulence != "none":  # wind.png: the gusts the aircraft felt
                from fwformation.analysis.windplot import plot_wind
                from fwformation.backends.atmosphere import field_parameters

                try:
                    wind_png = plot_wind(self.scn, recs["jsbsim"], self.dir.path, field_parameters(self.scn))
                except OSError as exc:
                    self.output_failure = OutputError(self.dir.path, f"cannot write wind.png: {exc.strerror or exc}")
                    wind_png = None
                if wind_png is not None:
                    self.summary["plots"].append(wind_png.name)
                    written.append(wind_png)
            for p in written:
                self.dir.wrote(p.name)

    # ------------------------------------------------------------------ stopping and the summary
    def stop(self, exc, status: str = "interrupted", message: str | None = None) -> None:
        """A signal (or an error) stopped the command: finish the run in progress with every row it recorded."""
        from fwformation.sim.recorder import RunEnd

        if status == "interrupted":
            self.stopped = exc
        else:
            self.error = message
        if self.current is not None:
            name, recorder, metrics, thin = self.current
            rows = recorder.rows_now()
            dt = self.scn.dt_s
            msg = message or getattr(exc, "message", "interrupted by the user (Ctrl-C)")
            when = max(rows - 1, 0) * dt if status == "interrupted" else rows * dt
            recorder.finish(rows, RunEnd(status, msg, None, when))
            self._done(name, recorder, metrics, thin)

    def finalize(self) -> None:
        """Write ``summary.json`` last (from the reserved space) and say what was written."""
        s = self.summary
        statuses = [v["status"] for v in s["backends"].values()]
        if self.stopped is not None or "interrupted" in statuses:
            from fwformation.sim.stops import received, signal_name

            s["status"] = "interrupted"
            sig = getattr(self.stopped, "signum", None) or received()
            during = next((n for n, v in s["backends"].items() if v["status"] == "interrupted"), None)
            s["interrupted"] = {"signal": signal_name(sig) if sig else "SIGINT",
                                "during": f"the {during} run" if during else "the writing of the outputs"}
        elif "fault" in statuses or self.output_failure is not None or self.error is not None:
            s["status"] = "fault"
        if self.error is not None:
            s["error"] = self.error
        if self.output_failure is not None:
            s["output_error"] = str(self.output_failure)
            self.code = EXIT_FAULT
        if self.acmi is not None and s["backends"]:
            s["acmi"] = str(self.acmi)
        s["outputs"] = list(self.dir.outputs) + ["summary.json"]
        try:
            self.reservation.write_json(s)
            self.dir.wrote("summary.json")
        except OutputError as exc:
            self.code = EXIT_FAULT
            _say(f"error: {exc}: summary.json could not be written (the CSV files hold every row that fit)", err=True)

    def report(self) -> None:
        s = self.summary
        scn = self.scn
        for name, entry in s["backends"].items():
            _say(f"{scn.name} on {name}: {entry['status']}, {entry['t_end_s']:.2f} s simulated in {entry['wall_s']:.2f} s")
            _say(f"  {'agent':<8}{'rms m':>11}{'final m':>11}{'final att deg':>15}{'t<1m s':>9}{'sat':>7}")
            for aid, m in entry["followers"].items():
                cells = [_cell(m["pos_err_rms_m"], ".4g"), _cell(m["pos_err_final_m"], ".3g"),
                         _cell(m["att_err_final_deg"], ".3g"), _cell(m["time_to_1m_s"], ".2f"), _cell(m["saturated_frac"], ".3f")]
                _say(f"  {aid:<8}{cells[0]:>11}{cells[1]:>11}{cells[2]:>15}{cells[3]:>9}{cells[4]:>7}")
            air = entry.get("leader_air")
            if air:  # the root's errors are against a reference that moved: say by how much
                _say(f"  the leader's reference rode the air (backend.leader_air): {-air['offset_d_m']:+.2f} m in height "
                     f"at the end, {air['max_abs_offset_m']:.2f} m at most; the root's errors are against it")
        if "comparison" in s:
            rows = s["comparison"]["followers"]
            ratios = [r["rms_ratio_jsbsim_over_kinematic"] for r in rows.values() if r["rms_ratio_jsbsim_over_kinematic"] is not None]
            six = [r["jsbsim_pos_err_rms_2nd_half_m"] for r in rows.values() if r["jsbsim_pos_err_rms_2nd_half_m"] is not None]
            kin = [r["kinematic_pos_err_rms_2nd_half_m"] for r in rows.values() if r["kinematic_pos_err_rms_2nd_half_m"] is not None]
            if ratios and six and kin:
                _say(f"6-DOF vs kinematic: worst follower RMS over the second half {max(six):.3g} m vs {max(kin):.3g} m; "
                     f"whole-run RMS ratio {min(ratios):.2f}..{max(ratios):.2f} (comparison.csv)")
        _say(f"outputs: {self.dir.path}/ ({', '.join(self.dir.outputs)})")
        if self.acmi is not None and "acmi" in s:
            o = self.origin
            _say(f"acmi: {s['acmi']} (Tacview ACMI 2.2, NED origin at {o[0]:g}, {o[1]:g}, {o[2]:g} m)")


def _mavlink_connect(mav, backend, scn):
    """Wait (bounded) for the peers: system ids on output links, the vehicles themselves for --backend mavlink."""
    from fwformation.errors import MavlinkError

    try:
        if hasattr(backend, "connect"):
            backend.connect(scn)
        else:
            mav.prepare()
    except MavlinkError as exc:
        mav.close()
        raise InputError(str(exc)) from None


def cmd_run(args, load, check_jsbsim_inputs, acmi_options, mavlink_session) -> int:
    """``fwformation run`` (see the module docstring); the helpers are the CLI's shared input checks."""
    from fwformation.backends import BACKENDS
    from fwformation.config.userdata import path_component
    from fwformation.formation.ideal import check_scenario
    from fwformation.io.budget import (DEFAULT_MAX_MEMORY, DEFAULT_MAX_OUTPUT, check_budget, estimate_run, parse_size,
                                       warn_free_space)
    from fwformation.io.report import Reservation
    from fwformation.io.rundir import LOCK_NAME, RUN_OUTPUTS, check_output_file, open_run_dir
    from fwformation.sim import stops

    if args.backend not in BACKENDS + ("both",):
        raise InputError(f"--backend: unknown backend {args.backend!r} (available: {', '.join(BACKENDS + ('both',))})")
    max_output = parse_size(args.max_output, "--max-output") if args.max_output else DEFAULT_MAX_OUTPUT
    max_memory = parse_size(args.max_memory, "--max-memory") if args.max_memory else DEFAULT_MAX_MEMORY
    scn = load(args.scenario, args.duration, args.seed)
    names = ["kinematic", "jsbsim"] if args.backend == "both" else [args.backend]
    if "jsbsim" in names:
        check_jsbsim_inputs(scn)
    origin = acmi_options(args) if args.acmi else None
    rep = check_scenario(scn)
    problem = rep.first_problem()
    if problem and not args.allow_infeasible:
        raise InputError(f"{scn.source}: {problem} (see `fwformation check`; --allow-infeasible runs it anyway)")
    out = Path(args.out).expanduser() if args.out else Path("out") / path_component(scn.name)
    acmi = (check_output_file(args.acmi, "--acmi", [out / n for n in (*RUN_OUTPUTS, LOCK_NAME)], [scn.source])
            if args.acmi else None)
    est = estimate_run(scn, _extra_columns(names), args.acmi_rate if args.acmi else None, not args.no_plots)
    check_budget(est, max_output, max_memory)
    mav = mavlink_session(args, scn, names)
    first = None
    if mav is not None:  # the links are made before the directory is touched: a refusal (exit 2) writes nothing
        from fwformation.backends import get_backend

        first = get_backend(names[0], **mav.backend_options) if names[0] == "mavlink" else get_backend(names[0])
        try:
            _mavlink_connect(mav, first, scn)
        except BaseException:  # Ctrl-C while waiting for the vehicles too: the links closed, a SITL fleet stopped
            mav.close()
            raise
    try:
        rundir = open_run_dir(out)
    except InputError:
        if mav is not None:
            mav.close()
        raise
    warn_free_space(est, rundir.path)
    try:
        rundir.clear_earlier()
        reservation = Reservation(rundir.path / "summary.json", 4096 + 1536 * scn.dag.n * len(names))
    except (InputError, OutputError):
        if mav is not None:
            mav.close()
        rundir.release()
        raise
    job = _Run(args, scn, rep, names, mav, rundir, acmi, origin, reservation, first)
    try:
        try:
            job.fly()
        except KeyboardInterrupt as exc:
            job.stop(exc)
        except MemoryError:  # the machine had less than the estimate (or the limit was raised): a fault, rows kept
            started = job.current is not None  # then the run's recording ended as this fault and says so
            job.stop(None, "fault", "out of memory")
            job.code = EXIT_FAULT
            if not started:
                _say("fault: out of memory", err=True)
        except BaseException as exc:  # an input error of a later backend, or a bug: the rows so far are kept
            job.stop(exc, "fault", f"stopped by an error: {type(exc).__name__}: {exc}")
            raise
    finally:
        with stops.critical():  # a signal now waits until the summary is written (the first one was raised already)
            job.finalize()
            rundir.release()
    job.report()
    interrupted = any(v["status"] == "interrupted" for v in job.summary["backends"].values())
    if job.stopped is not None or interrupted:
        import signal

        sig = getattr(job.stopped, "signum", None) or stops.received() or signal.SIGINT
        return 128 + int(sig)  # 130 for Ctrl-C, 143 for SIGTERM
    return job.code
