"""Recording a run: rows kept whole in memory, or streamed to sinks in chunks as the run goes.

:func:`fwformation.sim.loop.simulate` writes every control step's row (the
agents' frames, commands, saturation flags, errors and the backend's extra
signals) into a :class:`Recorder`'s buffers. Two modes:

* **in memory** (no sinks, the library default): the buffers hold the whole
  run and :meth:`Recorder.recording` returns it as a
  :class:`~fwformation.sim.types.Recording`, exactly as before streaming existed;
* **streaming** (``Recorder(sinks=[...])``, what ``fwformation run`` does):
  the buffers hold :data:`CHUNK_ROWS` (step, agent) rows; each time they fill,
  and once more when the run ends for whatever reason (normal end, fault,
  Ctrl-C, SIGTERM, an output that cannot be written), the rows are handed to
  every sink in order. Memory then stays bounded whatever the duration: the
  buffers, plus what each sink keeps (:class:`MetricsSink`: 8 bytes per
  (step, agent) for the second-half RMS; :class:`ThinSink`: a bounded copy
  for the figures).

A hand-off is a :func:`fwformation.sim.stops.critical` section: a signal never
leaves a chunk half-written. A file sink that hits a full disk truncates
its file to the last complete step and raises :class:`OutputFull`; the sinks
after it then get only the rows the file holds, so the CSV, the metrics and
``summary.json`` agree, and the run ends as a fault (exit 3).

:class:`AppendFile` is the one way sinks write files: a unique temporary
name beside the final one (``.NAME.PID.TOKEN.partial``, mode 0666 less the
umask, like any file), appended with ``os.write`` (so the bytes on disk are
known exactly after ``ENOSPC``) and renamed into place when the sink closes.
"""

from __future__ import annotations

import errno
import logging
import math
import os
import secrets
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fwformation.errors import OutputError, OutputFull
from fwformation.sim import stops

__all__ = ["CHUNK_ROWS", "ROWS_SLOT", "RunMeta", "RunEnd", "Sink", "Recorder", "AppendFile",
           "partial_name", "MetricsSink", "ThinSink", "THIN_BUDGET", "metrics_of"]

log = logging.getLogger(__name__)

#: (step, agent) rows per chunk when streaming: ~2.5 MB of buffers, ~4 MB of CSV
CHUNK_ROWS = 16384
#: (step, agent) rows a ThinSink keeps at most (about 200 bytes each, and 8 per extra signal)
THIN_BUDGET = 250_000
#: the slot of a compiled lane's counter array that holds the steps recorded (``Recorder.counters``)
ROWS_SLOT = 2

_FULL_ERRNOS = {errno.ENOSPC, getattr(errno, "EDQUOT", errno.ENOSPC), errno.EFBIG}


@dataclass(frozen=True)
class RunMeta:
    """What every sink learns when a run's recording opens."""

    backend: str
    ids: tuple
    root: int
    extra_names: tuple
    dt_s: float
    n_steps: int  # K: the run has K + 1 rows when it ends normally


@dataclass
class RunEnd:
    """How a recording ended: ``status`` ok | fault | interrupted, and ``rows`` steps recorded."""

    status: str = "ok"
    message: str = ""
    fault_agent: str | None = None
    fault_time_s: float | None = None
    wall_s: float = 0.0
    rows: int = 0


class Sink:
    """Receives a run's rows. ``write`` gets a :class:`~fwformation.sim.types.Recording` of consecutive steps from ``row0``."""

    def open(self, meta: RunMeta) -> None:  # pragma: no cover - interface
        """A run's recording opens: ``meta`` says who, how many steps and which extra columns."""
        pass

    def write(self, chunk, row0: int) -> None:  # pragma: no cover - interface
        """Rows of consecutive steps, ``chunk`` (a Recording) starting at step ``row0``."""
        pass

    def close(self, end: RunEnd) -> None:  # pragma: no cover - interface
        """The recording ended, as ``end`` says; the sink finishes its output."""
        pass


def partial_name(path: Path) -> Path:
    """A temporary name beside ``path`` unique to this process: ``.NAME.PID.TOKEN.partial``."""
    path = Path(path)
    return path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.partial")


class AppendFile:
    """A file written by appending under a unique temporary name, renamed into place by :meth:`commit`.

    ``append`` raises :class:`OutputFull` on a full disk after cutting the
    file back to its last complete line (``written`` says how many bytes of
    that append stayed), :class:`OutputError` on any other write error.
    """

    def __init__(self, path):
        self.path = Path(path)
        self.tmp = partial_name(self.path)
        try:
            self.fd = os.open(self.tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), 0o666)
        except OSError as exc:
            raise OutputError(self.path, f"cannot create: {exc.strerror or exc}") from None
        self.size = 0
        self.done = False

    def append(self, data: bytes) -> None:
        """Append ``data`` (bytes) at the end of the file.

        Raises
        ------
        OutputFull
            When the disk is full: the file is cut back to the last complete line, whose length it carries.
        OutputError
            On any other write error.
        """
        view = memoryview(data)
        off = 0
        while off < len(view):
            try:
                off += os.write(self.fd, view[off:off + (1 << 22)])
            except OSError as exc:
                if exc.errno in _FULL_ERRNOS:
                    last = data.rfind(b"\n", 0, off)
                    keep = last + 1 if last >= 0 else 0
                    self.truncate(self.size + keep)
                    raise OutputFull(self.path, f"{exc.strerror or 'no space left on device'}", keep) from None
                raise OutputError(self.path, f"cannot write: {exc.strerror or exc}") from None
        self.size += len(data)

    def truncate(self, size: int) -> None:
        """Cut the file to ``size`` bytes (the appends go on from there)."""
        os.ftruncate(self.fd, size)
        os.lseek(self.fd, size, os.SEEK_SET)
        self.size = size

    def commit(self) -> Path:
        """Close and rename into place (also after a full disk: the file is valid up to its last line)."""
        if self.done:
            return self.path
        self.done = True
        os.close(self.fd)
        try:
            os.replace(self.tmp, self.path)
        except OSError as exc:
            raise OutputError(self.path, f"cannot rename {self.tmp.name} into place: {exc.strerror or exc}") from None
        return self.path

    def discard(self) -> None:
        """Close and remove the temporary file."""
        if self.done:
            return
        self.done = True
        os.close(self.fd)
        try:
            os.unlink(self.tmp)
        except OSError:
            pass


class Recorder:
    """The row buffers of one run and the sinks they are handed to (see the module docstring).

    Parameters
    ----------
    sinks : sequence of Sink, optional
        Empty (default): keep the whole run in memory. Otherwise stream in chunks;
        a file sink first (its rows decide what the later sinks get on a full disk).
    chunk_rows : int
        (step, agent) rows per chunk when streaming.
    """

    def __init__(self, sinks=(), chunk_rows: int = CHUNK_ROWS):
        self.sinks = list(sinks)
        self.chunk_rows = max(1, int(chunk_rows))
        self.allocated = False
        self.finished = False
        self.failure: OutputError | None = None
        self.end = RunEnd()
        self.row0 = 0  # the step held in buffer row 0
        self.committed = 0  # steps handed to the sinks
        self.rows = 0  # steps recorded so far (the generic loop keeps it current)
        self.counters = np.zeros(16, dtype=np.int64)  # a compiled lane's counters: slot ROWS_SLOT = steps recorded

    def rows_now(self) -> int:
        """The steps recorded so far, by the generic loop or a compiled lane."""
        return max(self.rows, int(self.counters[ROWS_SLOT]))

    @property
    def streaming(self) -> bool:
        """True when rows go to sinks as they are recorded."""
        return bool(self.sinks)

    def allocate(self, scn, backend_name: str, extra_names=(), more=None) -> None:
        """Make the buffers (whole run, or one chunk) and open the sinks (a CSV's header is written here).

        Parameters
        ----------
        scn : Scenario
            The run's scenario (its agents, ``n_steps`` and ``dt_s``).
        backend_name : str
        extra_names : sequence of str
            The backend's extra signals, in its order (from its first state); the column set is
            fixed here, a signal that appears later is not recorded.
        more : (names, columns), optional
            Columns kept elsewhere (a run's links and estimates, :mod:`fwformation.sim.knowledge`):
            their names, after the backend's, and ``columns(stop, start) -> {name: (stop - start, N)}``.

        Raises
        ------
        OutputError
            A sink could not open its file.
        """
        n, K = scn.dag.n, scn.n_steps
        self.n, self.K, self.dt = n, K, scn.dt_s
        C = K + 1 if not self.streaming else max(1, min(K + 1, self.chunk_rows // n))
        self.C = C
        self.extra_names = tuple(extra_names)
        self.g = np.zeros((C, n, 4, 4))
        self.cmd = np.zeros((C, n, 6))
        self.act = np.zeros((C, n), dtype=bool)
        self.pe = np.zeros((C, n))
        self.ae = np.zeros((C, n))
        self.block = np.full((C, n, len(self.extra_names)), np.nan)
        self.more = more
        more_names = tuple(more[0]) if more is not None else ()
        self.meta = RunMeta(backend_name, tuple(scn.dag.ids), int(scn.dag.root), self.extra_names + more_names, scn.dt_s, K)
        self.allocated = True
        if self.streaming:
            with stops.critical():
                for s in self.sinks:
                    try:
                        s.open(self.meta)
                    except OutputError as exc:
                        self.failure = self.failure or exc
                if self.failure is not None:
                    raise self.failure

    @property
    def buffers(self) -> tuple:
        """``(g, cmd, active, pos_err, att_err, extras block)``, each with a leading dimension of ``C`` steps."""
        return self.g, self.cmd, self.act, self.pe, self.ae, self.block

    @property
    def flush_every(self) -> int | None:
        """Steps per chunk when streaming (hand off when ``rows - row0`` reaches it), else None."""
        return self.C if self.streaming else None

    def _chunk(self, m: int):
        from fwformation.sim.types import Recording

        names = self.extra_names
        extras = {nm: self.block[:m, :, q] for q, nm in enumerate(names)}
        if self.more is not None:
            extras.update(self.more[1](self.row0 + m, self.row0))
        return Recording(
            backend=self.meta.backend, ids=self.meta.ids, root=self.meta.root,
            t=np.arange(self.row0, self.row0 + m) * self.dt,
            g=self.g[:m], cmd=self.cmd[:m], active=self.act[:m], pos_err_m=self.pe[:m], att_err_rad=self.ae[:m],
            extras=extras,
        )

    def flush(self, rows: int) -> int:
        """Hand steps ``row0 .. rows-1`` to the sinks (a critical section: signals wait).

        Parameters
        ----------
        rows : int
            The steps recorded so far; the buffers' rows ``0 .. rows - row0 - 1`` are handed over.

        Returns
        -------
        int
            The new ``row0`` (``rows``): the buffers are free again.

        Raises
        ------
        OutputError
            A file sink failed (``OutputFull``: the disk is full; the later sinks got the rows it holds).
        """
        if not self.streaming:
            return self.row0
        with stops.critical():
            self._hand(rows)
        return self.row0

    def _hand(self, rows: int) -> None:
        m = rows - self.row0
        if m <= 0 or self.failure is not None:
            return
        chunk = self._chunk(m)
        keep = m
        failure = None
        for s in self.sinks:
            part = chunk if keep == m else _head(chunk, keep)
            try:
                s.write(part, self.row0)
            except OutputFull as exc:
                if failure is None:  # the first file sink decides what the rest get
                    keep = min(keep, exc.rows)
                failure = failure or exc
            except OutputError as exc:
                failure = failure or exc
                if keep == m:
                    keep = 0
        self.committed = self.row0 + keep
        self.row0 = rows
        if failure is not None:
            self.failure = failure
            raise failure

    def finish(self, rows: int, end: RunEnd) -> RunEnd:
        """The last hand-off and every sink closed (idempotent; a critical section: signals wait).

        Parameters
        ----------
        rows : int
            The steps recorded.
        end : RunEnd
            How the run ended; a failure of the last hand-off turns it into a fault.

        Returns
        -------
        RunEnd
            The final one (``rows``: the steps the sinks hold), also kept as ``self.end``.
        """
        if self.finished:
            return self.end
        with stops.critical():
            if self.finished:
                return self.end
            self.finished = True
            if not self.streaming:
                end.rows = rows
                self.committed = rows
            else:
                before = self.failure  # a failure the run already ended on (and says so)
                if self.allocated:
                    try:
                        self._hand(rows)
                    except OutputError:
                        pass
                if self.failure is not None and self.failure is not before:  # the last hand-off failed
                    if end.status != "fault":
                        end.status = "fault"
                        end.message = f"the outputs could not be written: {self.failure}"
                        end.fault_agent = None
                        end.fault_time_s = self.committed * self.meta.dt_s if self.allocated else 0.0
                    else:
                        end.message = f"{end.message}; then the outputs could not be written: {self.failure}"
                end.rows = self.committed
                for s in self.sinks:
                    try:
                        s.close(end)
                    except OutputError as exc:
                        log.error("%s", exc)
                        self.failure = self.failure or exc
            self.end = end
        return end

    def recording(self):
        """The :class:`~fwformation.sim.types.Recording` of the run: its rows (in memory), or none (streamed)."""
        from fwformation.sim.types import Recording

        e = self.end
        if not self.allocated:
            ids = ()
            g = np.zeros((0, 0, 4, 4))
            z = np.zeros((0, 0))
            return Recording(backend="", ids=ids, root=0, t=np.zeros(0), g=g, cmd=np.zeros((0, 0, 6)),
                             active=z.astype(bool), pos_err_m=z, att_err_rad=z, extras={}, status=e.status,
                             message=e.message, fault_agent=e.fault_agent, fault_time_s=e.fault_time_s, wall_s=e.wall_s)
        rows = 0 if self.streaming else e.rows
        names = self.extra_names
        if names:
            cols = np.ascontiguousarray(self.block[:rows].transpose(2, 0, 1))
            extras = {nm: cols[q] for q, nm in enumerate(names)}
        else:
            extras = {}
        if self.more is not None and not self.streaming:
            extras.update(self.more[1](rows, 0))
        return Recording(
            backend=self.meta.backend, ids=self.meta.ids, root=self.meta.root, t=np.arange(rows) * self.dt,
            g=self.g[:rows], cmd=self.cmd[:rows], active=self.act[:rows], pos_err_m=self.pe[:rows],
            att_err_rad=self.ae[:rows], extras=extras, status=e.status, message=e.message, fault_agent=e.fault_agent,
            fault_time_s=e.fault_time_s, wall_s=e.wall_s, streamed=self.committed if self.streaming else 0,
        )


def _head(chunk, m: int):
    """The first ``m`` steps of a chunk."""
    from fwformation.sim.types import Recording

    return Recording(backend=chunk.backend, ids=chunk.ids, root=chunk.root, t=chunk.t[:m], g=chunk.g[:m],
                     cmd=chunk.cmd[:m], active=chunk.active[:m], pos_err_m=chunk.pos_err_m[:m],
                     att_err_rad=chunk.att_err_rad[:m], extras={k: v[:m] for k, v in chunk.extras.items()})


# ------------------------------------------------------------------ metrics
def _f(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _time_to(err: np.ndarray, t: np.ndarray, threshold: float):
    """The first time after which ``err`` stays below ``threshold``, or None.

    A non-finite sample counts as not below: a run that went NaN never "stays below".
    """
    above = np.flatnonzero(~(err < threshold))
    if len(above) == 0:
        return float(t[0])
    if above[-1] == len(err) - 1:
        return None
    return float(t[above[-1] + 1])


def _rms(x: np.ndarray):
    """RMS over the finite samples (None without any)."""
    fin = np.isfinite(x)
    if not fin.all():
        x = x[fin]
    if len(x) == 0:
        return None
    return _f(np.sqrt(np.mean(x**2)))


def _max(x: np.ndarray):
    fin = np.isfinite(x)
    if not fin.all():
        x = x[fin]
    return _f(x.max()) if len(x) else None


class MetricsSink(Sink):
    """Per-agent metrics of the rows it is handed (what ``summary.json`` reports).

    Keeps the position-error series (8 bytes per (step, agent), for the
    second-half RMS), the attitude error of the last step, the saturated
    counts and the extras' maxima. :meth:`metrics` gives the same dict as
    :func:`fwformation.io.report.follower_metrics` on the whole recording.
    """

    EXTRA = ("body_roll", "load_factor", "alpha_rad")

    def __init__(self):
        self.meta = None

    def open(self, meta: RunMeta) -> None:
        """Start the metrics of a run of ``len(meta.ids)`` agents."""
        n = len(meta.ids)
        self.meta = meta
        self.parts: list = []
        self.rows = 0
        self.t_last = None
        self.sat = np.zeros(n, dtype=np.int64)
        self.ae_last = None
        self.extra = set(self.EXTRA) <= set(meta.extra_names)
        self.roll_seen = np.zeros(n, dtype=bool)
        self.ext_max = {k: np.full(n, np.nan) for k in ("bank", "nz", "alpha")}

    def write(self, chunk, row0: int) -> None:
        """Accumulate the position errors, saturation counts and last attitude errors of ``chunk``."""
        m = len(chunk.t)
        if m == 0:
            return
        self.parts.append(np.array(chunk.pos_err_m))
        self.sat += chunk.active.sum(axis=0)
        self.ae_last = np.array(chunk.att_err_rad[-1])
        self.t_last = float(chunk.t[-1])
        self.rows += m
        if self.extra:
            ex = chunk.extras
            roll = ex["body_roll"]
            self.roll_seen |= ~np.all(np.isnan(roll), axis=0)
            for key, col, fn in (("bank", roll, np.abs), ("nz", ex["load_factor"], None), ("alpha", ex["alpha_rad"], None)):
                vals = fn(col) if fn is not None else col
                self.ext_max[key] = np.fmax(self.ext_max[key], np.fmax.reduce(vals, axis=0))

    def close(self, end: RunEnd) -> None:
        """Nothing to finish: the metrics are read from the sink after the run."""
        pass

    def series(self) -> np.ndarray:
        """The position errors (T, N) handed so far."""
        if not self.parts:
            return np.zeros((0, len(self.meta.ids)))
        if len(self.parts) > 1:
            self.parts = [np.concatenate(self.parts)]
        return self.parts[0]

    def metrics(self) -> dict:
        """Per agent: role, pos_err_rms_m (whole run), pos_err_rms_2nd_half_m, pos_err_max_m, pos_err_final_m,
        att_err_final_deg, time_to_1m_s, saturated_frac (None where there is nothing finite to report)."""
        meta = self.meta
        pe = self.series()
        T = pe.shape[0]
        half = T // 2
        t = np.arange(T) * meta.dt_s
        out = {}
        for k, aid in enumerate(meta.ids):
            col = pe[:, k]
            out[aid] = {
                "role": "root" if k == meta.root else "follower",
                "pos_err_rms_m": _rms(col) if T else None,
                "pos_err_rms_2nd_half_m": _rms(col[half:]) if T else None,
                "pos_err_max_m": _max(col) if T else None,
                "pos_err_final_m": _f(col[-1]) if T else None,
                "att_err_final_deg": _f(math.degrees(self.ae_last[k])) if T else None,
                "time_to_1m_s": _time_to(col, t, 1.0) if T else None,
                "saturated_frac": _f(int(self.sat[k]) / T) if T else None,
            }
        return out

    def extra_maxima(self) -> dict:
        """Per agent: max |bank|, max load factor, max alpha (deg), when the backend recorded them."""
        out = {}
        if not self.extra or self.rows == 0:
            return out
        for k, aid in enumerate(self.meta.ids):
            if not self.roll_seen[k]:
                continue
            out[aid] = {
                "max_bank_deg": _f(np.degrees(self.ext_max["bank"][k])),
                "max_load_factor": _f(self.ext_max["nz"][k]),
                "max_alpha_deg": _f(np.degrees(self.ext_max["alpha"][k])),
            }
        return out


def metrics_of(rec) -> MetricsSink:
    """A :class:`MetricsSink` fed a whole in-memory recording (one chunk)."""
    m = MetricsSink()
    m.open(RunMeta(rec.backend, tuple(rec.ids), int(rec.root), tuple(rec.extras), _dt_of(rec), max(rec.n_rows - 1, 0)))
    m.write(rec, 0)
    return m


def _dt_of(rec) -> float:
    return float(rec.t[1] - rec.t[0]) if rec.n_rows > 1 else 1.0


class ThinSink(Sink):
    """A bounded copy of the run for the figures: every ``stride``-th step and the last one, extras included.

    ``stride`` is chosen when the recording opens so that at most ``budget``
    (step, agent) rows are kept (stride 1, every step, for the bundled scenarios).
    """

    def __init__(self, budget: int = THIN_BUDGET):
        self.budget = max(1, int(budget))

    def open(self, meta: RunMeta) -> None:
        """Choose the stride that keeps about ``budget`` samples for the run ``meta``."""
        self.meta = meta
        n = max(1, len(meta.ids))
        self.stride = max(1, math.ceil((meta.n_steps + 1) * n / self.budget))
        self.keep: list = []
        self.last = None  # the latest chunk's last step, when it was not a kept one

    def write(self, chunk, row0: int) -> None:
        """Keep every stride-th step of ``chunk`` (counted from step 0 of the run), and its last step aside."""
        m = len(chunk.t)
        if m == 0:
            return
        first = (-row0) % self.stride
        idx = np.arange(first, m, self.stride)
        if len(idx):
            self.keep.append(_take(chunk, idx))
        last_global = row0 + m - 1
        self.last = None if last_global % self.stride == 0 else _take(chunk, np.array([m - 1]))

    def close(self, end: RunEnd) -> None:
        """Nothing to finish: the kept rows are read from the sink after the run."""
        pass

    def recording(self, end: RunEnd | None = None):
        """The kept steps as a :class:`~fwformation.sim.types.Recording` (``stride`` apart, the last step included)."""
        from fwformation.sim.types import Recording

        parts = self.keep + ([self.last] if self.last is not None else [])
        meta = self.meta
        n = len(meta.ids)
        if parts:
            cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        else:
            cat = {"t": np.zeros(0), "g": np.zeros((0, n, 4, 4)), "cmd": np.zeros((0, n, 6)),
                   "active": np.zeros((0, n), bool), "pe": np.zeros((0, n)), "ae": np.zeros((0, n))}
        e = end or RunEnd()
        extras = {k[2:]: v for k, v in cat.items() if k.startswith("x:")}
        return Recording(backend=meta.backend, ids=meta.ids, root=meta.root, t=cat["t"], g=cat["g"], cmd=cat["cmd"],
                         active=cat["active"], pos_err_m=cat["pe"], att_err_rad=cat["ae"], extras=extras,
                         status=e.status, message=e.message, fault_agent=e.fault_agent, fault_time_s=e.fault_time_s,
                         wall_s=e.wall_s)


def _take(chunk, idx) -> dict:
    out = {"t": chunk.t[idx].copy(), "g": chunk.g[idx].copy(), "cmd": chunk.cmd[idx].copy(),
           "active": chunk.active[idx].copy(), "pe": chunk.pos_err_m[idx].copy(), "ae": chunk.att_err_rad[idx].copy()}
    for name, col in chunk.extras.items():
        out[f"x:{name}"] = np.array(col[idx])
    return out
