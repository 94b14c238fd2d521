"""The one lockstep loop, written once for every backend.

Per control step ``t_k = k dt``:

1. the root tracks the reference (``g_bar = I``) with the Theorem 3 law;
2. level by level down the DAG, each follower's virtual parent is the convex
   combination of its parents' *current* configurations, with their twists of
   this step (the commands they were just given, or what a backend measured),
   its slot attitude ``R_bar(t)`` comes from Theorem 1 for that twist (P-RTI:
   recomputed every step) and its command from Theorem 3, then saturation;
3. the backend advances every agent by ``dt`` (``backend.step(commands)``) and
   the reference is integrated the same way, ``g_ref <- g_ref exp(dt xi_ref)``. In turbulence, on a
   backend that reports the wind, the root's ``xi_ref`` carries the air's vertical motion
   (``backend.leader_air``, :mod:`fwformation.sim.airmass`): the reference rides the air.

With ``prti_feedforward: exact`` (the default) and a time-varying reference,
``xi_ref`` of a step is the reference twist at the step's *midpoint* (the root
is commanded it and the reference advanced with it), every agent's feed-forward
is the chord of its exact ideal trajectory over the step, and what a parent
passes to its children is its command less that step's correction, its twist
at ``t_k`` (:mod:`fwformation.formation.prti`). The commands are held over the
step, so this is what makes the loop exact to second order in ``dt`` at every
DAG level.

The recorder (:class:`fwformation.sim.recorder.Recorder`) keeps every step in
preallocated arrays, or streams them to sinks (the CLI's CSV) in chunks; a
fault (a non-finite state, an infeasible slot, a backend's own fault, an
output that cannot be written) or Ctrl-C/SIGTERM ends the run with every row
up to then and a status that says what happened.
"""

from __future__ import annotations

import logging
import math
import time
from typing import Callable

import numpy as np

from fwformation.errors import OutputError, SimulationFault
from fwformation.formation.controller import make_controller
from fwformation.formation.ideal import ideal_slot_rates, initial_configurations
from fwformation.formation.prti import exact_feedforward, twist_on
from fwformation.geometry.lie import se3_exp
from fwformation.sim.airmass import LeaderAir
from fwformation.sim.types import ExtraColumns, Recording

__all__ = ["simulate"]

log = logging.getLogger(__name__)


class _SlotRates:
    """The feed-forward table of ``prti_feedforward: ideal`` or ``exact``, computed in chunks of steps.

    ``ideal``: the rigid ideal formation's slot rates (N, 3) per step
    (:func:`fwformation.formation.ideal.ideal_slot_rates`); ``exact``: the exact
    P-RTI table (N, 12) per step (:func:`fwformation.formation.prti.exact_feedforward`).
    ``None`` rows (zero feed-forward) when the reference twist is constant:
    every slot is then RTI and its ideal rate is zero.
    """

    CHUNK = 2048
    SAMPLE_S = 0.05  # ideal: the rigid formation's attitudes are sampled this often and the rates interpolated

    def __init__(self, scn, mode: str = "ideal"):
        self.scn = scn
        self.mode = mode
        self.stride = max(1, int(round(self.SAMPLE_S / scn.dt_s)))
        self.constant = scn.reference.is_constant(scn.duration_s)
        self.start = -1
        self.table = None

    def at(self, k: int):
        """The table's row of step ``k`` (None for a constant reference), computing its chunk if needed."""
        if self.constant:
            return None
        if self.table is None or not (self.start <= k < self.start + len(self.table)):
            ks = np.arange(k, min(k + self.CHUNK, self.scn.n_steps + 1))
            if self.mode == "exact":
                self.table = exact_feedforward(self.scn, ks)
            else:
                self.table = ideal_slot_rates(self.scn, ks, self.stride)
            self.start = k
        return self.table[k - self.start]


def _reference_stepper(engine: str):
    """``g exp(dt xi^)`` for the reference, compiled when the controller is."""
    if engine != "numpy":
        try:
            from fwformation.formation.kernels import integrate_one
        except ImportError:  # pragma: no cover
            pass
        else:
            return integrate_one
    return lambda g, xi, dt: g @ se3_exp(dt * xi)


class _RefTwist:
    """The reference twist of every step in tables of CHUNK steps (bounded memory for any duration).

    ``xi_ref(k dt)``, or with ``midpoint`` (``prti_feedforward: exact`` on a time-varying reference)
    ``xi_ref((k + 1/2) dt)`` from that midpoint's segment (:func:`fwformation.formation.prti.midpoint_twists`):
    each table is the slice of the whole run's array, computed from the same times.
    """

    CHUNK = _SlotRates.CHUNK

    def __init__(self, scn, midpoint: bool = False):
        self.ref, self.dt, self.K = scn.reference, scn.dt_s, scn.n_steps
        self.midpoint = midpoint
        self.start, self.end, self.table = 0, 0, None

    def table_at(self, k: int, length: int | None = None):
        """The table of ``length`` steps from step ``k`` (zeros past the last step)."""
        length = self.CHUNK if length is None else length
        stop = min(k + length, self.K + 1)
        tab = np.zeros((length, 6))
        if self.midpoint:
            tm = (np.arange(k, stop) + 0.5) * self.dt
            tab[: stop - k] = twist_on(self.ref, tm, self.ref.segment_index(tm))
        else:
            tab[: stop - k] = self.ref.twist(np.arange(k, stop) * self.dt)
        self.start, self.end, self.table = k, stop, tab
        return tab

    def at(self, k: int):
        """The twist of step ``k`` (a row of the current table, refilled when ``k`` leaves it)."""
        if not (self.start <= k < self.end):
            self.table_at(k)
        return self.table[k - self.start]


def _extra_values(extras):
    return extras.values if isinstance(extras, ExtraColumns) else None


def _extra_names(extras) -> tuple:
    return tuple(extras.names) if isinstance(extras, ExtraColumns) else tuple(extras)


def _lane_of(backend, ctrl, state):
    """The backend's compiled lane for this run (its optional ``fast_lane`` capability), or None."""
    offer = getattr(backend, "fast_lane", None)
    return offer(ctrl, state) if offer is not None else None


def _lane_tables(scn, rates, xis, n):
    """``tables_at(k) -> (feed-forward (L, N, 3|12), reference twists (L, 6), start)`` for the lane, L steps from
    ``start = k``; its ``constant`` is true when there is no feed-forward table (a constant reference: the lane
    then passes the commands as the parents' twists, as the generic loop does)."""
    constant = rates is None or rates.constant
    zeros = np.zeros((_SlotRates.CHUNK, n, 12 if rates is not None and rates.mode == "exact" else 3))

    def at(k):
        if constant:
            table, start = zeros, k
        else:
            rates.at(k)
            table, start = rates.table, rates.start
        return table, xis.table_at(start, len(table)), start

    at.constant = constant
    return at


def simulate(scenario, backend, progress: Callable[[int], None] | None = None, engine: str = "auto",
             on_step: Callable | None = None, lane: bool | None = None, recorder=None) -> Recording:
    """Run a scenario on a backend.

    Parameters
    ----------
    scenario : Scenario
    backend : Backend
    progress : callable, optional
        Called with the number of steps done since the last call.
    on_step : callable, optional
        ``on_step(k, t, state, out)`` after step k is recorded and before the
        backend advances: the state at ``t = k dt`` and the controller's
        :class:`ControlOutput` (e.g. to stream the commands over MAVLink). A
        :class:`SimulationFault` it raises ends the run like a backend's.
    engine : {"auto", "numba", "numpy"}
        Which implementation of the controller step to use (same results).
    lane : bool, optional
        ``None`` (default): hand the loop to the backend's compiled lane
        (its ``fast_lane(ctrl, state)`` capability: bit-identical, one compiled
        call per FDM step) when it offers one for this controller and there
        is no ``on_step``; ``False``: never.
    recorder : fwformation.sim.recorder.Recorder, optional
        Where the rows go. Default: a new in-memory one (the returned
        Recording holds every row). A streaming recorder hands them to its
        sinks as the run goes; the Recording then carries the status only
        (``streamed`` rows were handed over).

    Returns
    -------
    Recording
        Always returned, also after a fault, Ctrl-C or SIGTERM (``status``
        says which). A signal that arrives after the last row is recorded
        (while the outputs are finished) is re-raised once they are.
    """
    run = _Run(scenario, backend, recorder, engine, progress)
    try:
        try:
            state = run.start()
            if not run.hand_to_lane(state, lane is not False and on_step is None):
                run.generic_loop(state, on_step)
        except (SimulationFault, OutputError, KeyboardInterrupt) as exc:
            run.ended_by(exc)
        except BaseException as exc:  # the machine (MemoryError) or a bug: the recording ends as a fault, then it goes on
            run.ended_by_error(exc)
            raise
        finally:
            backend.close()
    finally:
        run.finish()
    return run.recording()


class _Run:
    """One run of :func:`simulate`: what its steps share, and the steps themselves.

    ``start`` (the backend's start and the recorder's buffers), ``hand_to_lane`` (the backend's
    compiled lane runs every step) or ``generic_loop`` (one control step at a time: ``_control``,
    ``_record``, then the backend and the reference advance), ``ended_by`` (a fault, an output
    error or Ctrl-C: the status), ``finish`` (the recorder's last rows and the run's end).
    """

    def __init__(self, scn, backend, recorder, engine, progress):
        from fwformation.sim.recorder import Recorder

        self.scn, self.backend, self.progress = scn, backend, progress
        self.rec = recorder if recorder is not None else Recorder()
        mode = scn.controller.prti_feedforward
        self.rates = _SlotRates(scn, mode) if mode in ("ideal", "exact") else None
        # the reference (and the root's command) at each step's midpoint with the exact feed-forward
        self.xis = _RefTwist(scn, midpoint=mode == "exact" and not self.rates.constant)
        # a backend may narrow the controller's saturation limits to what its vehicles can follow
        narrow = getattr(backend, "controller_scenario", None)
        self.ctrl = make_controller(narrow(scn) if narrow is not None else scn, engine)
        self.advance = _reference_stepper(engine)
        self.status, self.message, self.who, self.when = "ok", "", None, None
        self.rows = 0
        self.t0 = time.perf_counter()
        self.g_ref = scn.reference.g0.copy()
        self.air = LeaderAir(scn, (), True)  # off until the backend has started (start: its extras say if it can)
        self.know = None
        self.names = ()
        self._warned = False  # extra signals that appeared after the start: said once

    def start(self):
        """Start the backend at the initial configurations and allocate the recording (with the knowledge columns)."""
        scn, backend, rec = self.scn, self.backend, self.rec
        state = backend.start(scn, initial_configurations(scn))
        self.names = _extra_names(state.extras)
        self.air = LeaderAir(scn, self.names, scn.backend.leader == "virtual")
        if scn.links is not None or scn.sensors is not None:
            self.know = _knowledge(scn, backend, state, self.xis.at(0))
            rec.allocate(scn, backend.name, self.names, (tuple(self.know.columns(0)), self.know.columns))
            self.know.chunk(rec.C)  # its recording block streamed with the recorder's chunks
        else:
            rec.allocate(scn, backend.name, self.names)
        return state

    def hand_to_lane(self, state, allowed: bool) -> bool:
        """Run every step in the backend's compiled lane when ``allowed`` and it offers one; False if it does not."""
        run_lane = _lane_of(self.backend, self.ctrl, state) if allowed else None
        if run_lane is None:
            return False
        rec, every = self.rec, self.rec.flush_every
        self.rows, err = run_lane(self.g_ref, _lane_tables(self.scn, self.rates, self.xis, self.scn.dag.n), rec.buffers,
                                  self.progress, know=self.know, flush=rec.flush if every else None, flush_every=every,
                                  last_step=self.scn.n_steps, counters=rec.counters,
                                  air=self.air if self.air.on else None)
        if err is not None:
            raise err
        return True

    def generic_loop(self, state, on_step) -> None:
        """Steps 0..K one at a time: check, control, record, observe, then advance the backend and the reference."""
        scn, rec, backend, xis, progress = self.scn, self.rec, self.backend, self.xis, self.progress
        K, dt, n = scn.n_steps, scn.dt_s, scn.dag.n
        every = rec.flush_every
        row0 = rec.row0
        xtab, xstart, xend = None, 0, 0  # the reference table of the steps xstart..xend-1 (refilled as k leaves it)
        for k in range(K + 1):
            g = state.g
            _check_finite(g, n, scn)
            if k >= xend:
                xtab, xstart = xis.table_at(k), k
                xend = xis.end
            # the root's reference and twist (riding the air: fwformation.sim.airmass) and the twist it advances by
            g_c, xc, xk = self.air.frame(self.g_ref, xtab[k - xstart], _extra_values(state.extras), scn.dag.root)
            out = self._control(k, g, g_c, xc, state)
            self._record(k - row0, g, out, state.extras)
            rec.rows = self.rows = k + 1
            if on_step is not None:
                on_step(k, k * dt, state, out)
            if k == K:
                break
            if every is not None and self.rows - row0 >= every:
                row0 = rec.flush(self.rows)
            state = backend.step(out.cmd)
            self.g_ref = self.advance(self.g_ref, xk, dt)
            self.air.advance()
            if progress is not None and (k + 1) % 100 == 0:
                progress(100)

    def _control(self, k, g, g_ref, xk, state):
        """The controller's step k on the true configurations, or on what the agents know (links, sensors)."""
        rates, know = self.rates, self.know
        slot = rates.at(k) if rates is not None else None
        if know is None:
            return self.ctrl.step(g_ref, xk, g, state.xi, slot)
        # the controller on what the agents know; the recorded errors against the truth
        gs, views = know.before(k, g)
        out = self.ctrl.step(g_ref, xk, gs, state.xi, slot, views=views)
        reported = state.xi if state.xi is not None else (out.src if out.src is not None else out.cmd)
        know.after(k, g, gs, g_ref, reported, out)
        return out

    def _record(self, r, g, out, ex) -> None:
        """Row r of the recorder's buffers: configurations, commands, saturation, errors, the backend's extra signals."""
        g_all, cmd_all, act_all, pe_all, ae_all, block = self.rec.buffers
        names = self.names
        g_all[r] = g
        cmd_all[r] = out.cmd
        act_all[r] = out.active
        pe_all[r] = out.pos_err_m
        ae_all[r] = out.att_err_rad
        if names:
            if isinstance(ex, ExtraColumns) and ex.names == names:
                block[r] = ex.values
            else:
                for q, nm in enumerate(names):
                    block[r, :, q] = ex[nm] if nm in ex else np.nan
        if not self._warned and ex and len(ex) != len(names) and any(nm not in names for nm in ex):
            self._warned = True
            log.warning("%s: extra signals that appeared after the start are not recorded: %s", self.backend.name,
                        ", ".join(sorted(str(nm) for nm in ex if nm not in names)))

    def ended_by(self, exc) -> None:
        """The status, message, agent and time of a run that a fault, an output error or Ctrl-C ended."""
        dt = self.scn.dt_s
        if isinstance(exc, SimulationFault):
            self.status, self.message, self.who = "fault", str(exc), exc.agent
            self.when = self.rows * dt if self.rows else 0.0
            log.warning("run ended at t = %.3f s: %s%s", self.when, self.message, f" ({self.who})" if self.who else "")
        elif isinstance(exc, OutputError):
            self.status, self.message = "fault", f"the outputs could not be written: {exc}"
            self.when = self.rec.committed * dt
            log.warning("run ended at t = %.3f s: %s", self.when, self.message)
        else:
            self.status, self.message = "interrupted", getattr(exc, "message", "interrupted by the user (Ctrl-C)")
            self.when = max(self.rows - 1, 0) * dt
            log.warning("run %s at t = %.3f s", self.message, self.when)

    def ended_by_error(self, exc) -> None:
        """The end of a run that an exception other than a fault ended: a fault at the last recorded step, so that
        the recording does not say ``ok`` (the exception itself is the caller's)."""
        self.status = "fault"
        self.message = ("out of memory" if isinstance(exc, MemoryError)
                        else f"stopped by an error: {type(exc).__name__}: {exc}")
        self.when = self.rows * self.scn.dt_s if self.rows else 0.0
        log.error("run ended at t = %.3f s: %s", self.when, self.message)

    def finish(self) -> None:
        """Close the recording: an empty one (a CSV with its header) if the backend did not start, then its end."""
        from fwformation.sim.recorder import RunEnd

        rec = self.rec
        try:
            if not rec.allocated:
                try:
                    rec.allocate(self.scn, self.backend.name, ())
                except OutputError as exc:
                    log.error("%s", exc)
        finally:
            rec.finish(max(self.rows, rec.rows_now()),
                       RunEnd(self.status, self.message, self.who, self.when, time.perf_counter() - self.t0))

    def recording(self) -> Recording:
        """The run's Recording, with the backend's ``info`` and the knowledge (links, estimates) attached."""
        out = self.rec.recording()
        out.info = dict(getattr(self.backend, "info", None) or {})
        out.info.update(self.air.info())
        out.knowledge = self.know
        return out


def _check_finite(g, n, scn) -> None:
    """SimulationFault naming the first agent whose configuration is not finite."""
    # the sum is finite when every entry is (cheap); the exact test only if not
    if not math.isfinite(g.sum()) and not np.isfinite(g).all():
        bad = int(np.argmax(~np.all(np.isfinite(g.reshape(n, -1)), axis=1)))
        raise SimulationFault("the state is not finite (NaN)", scn.agents[bad].id)


def _knowledge(scn, backend, state, xi_ref0):
    """The run's :class:`~fwformation.sim.knowledge.Knowledge` (links, estimators), after the backend's start."""
    from fwformation.formation.ideal import ideal_formation
    from fwformation.sim.knowledge import Knowledge

    sensed = np.ones(scn.dag.n, dtype=bool)
    if getattr(backend, "virtual", False):  # a virtual root is the exact reference
        sensed[scn.dag.root] = False
    know = Knowledge(scn, sensed)
    if scn.sensors is not None:  # the filters start from the true initial velocities
        _, xi_ideal, _, _ = ideal_formation(scn, xi_ref0)
        g0 = np.asarray(state.g, dtype=float)
        know.start(g0, np.einsum("nij,nj->ni", g0[:, :3, :3], np.asarray(xi_ideal)[:, 3:6]))
    if hasattr(backend, "knowledge"):  # the 6-DOF inner loop flies on the estimates too
        backend.knowledge = know
    return know
