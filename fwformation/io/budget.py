"""How much a run will write and keep, estimated before it starts, and the limits on both.

``fwformation run`` refuses a run whose estimate exceeds a limit (exit 2, with
the numbers) unless the limit is raised: ``--max-output`` (default
:data:`DEFAULT_MAX_OUTPUT`, the files: CSVs, ACMI, figures) and
``--max-memory`` (default :data:`DEFAULT_MAX_MEMORY`, what the streaming
recording keeps: 8 bytes per (step, agent) of position error for the
second-half RMS, its chunk buffers, the bounded copy for the figures and
the 6-DOF aircraft; with ``links`` or ``sensors`` also :func:`knowledge_bytes`:
the link schedule of the whole run, drawn before it, and the recording block of
the links' and estimators' columns, one chunk). ``fwformation sweep`` checks the
memory of its longest run. The estimates are within about 10 % for the bundled scenarios (the CSV
has 12 to 13 bytes per number); a free-space shortfall on the output's file
system is only warned about: a disk that fills during the run ends it with
every row that fit (exit 3).
"""

from __future__ import annotations

import math
import re
import shutil
from dataclasses import dataclass, field

from fwformation.errors import InputError

__all__ = ["DEFAULT_MAX_OUTPUT", "DEFAULT_MAX_MEMORY", "parse_size", "format_size", "RunEstimate", "estimate_run",
           "knowledge_columns", "knowledge_bytes"]

DEFAULT_MAX_OUTPUT = 10 * 10**9
DEFAULT_MAX_MEMORY = 2 * 10**9

#: numeric CSV columns of every backend (t and agent apart): x..rel_z
_BASE_COLUMNS = 19
_BYTES_PER_NUMBER = 12.5  # "%.9g" and a comma, measured 11.9-12.3 on the bundled scenarios
_ACMI_BYTES_PER_OBJECT = 75
_PLOTS_BYTES = 2 * 10**6
_AIRCRAFT_BYTES = 256 * 1024  # resident memory of one loaded JSBSim aircraft (bench: 0.20 MiB)

_SIZE = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([kKmMgGtT]?)[bB]?\s*$")
_UNIT = {"": 1, "k": 10**3, "m": 10**6, "g": 10**9, "t": 10**12}


def parse_size(text: str, flag: str) -> int:
    """``"10G"``, ``"500M"``, ``"1.5T"``, ``"2e9"`` (bytes; decimal units) -> bytes; InputError otherwise."""
    m = _SIZE.match(str(text))
    if not m:
        raise InputError(f"{flag}: expected a size such as 500M, 10G or 2e9 (bytes), got {str(text)[:40]!r}")
    value = float(m.group(1)) * _UNIT[m.group(2).lower()]
    if not (math.isfinite(value) and value > 0):
        raise InputError(f"{flag}: must be a positive size, got {str(text)[:40]!r}")
    return int(value)


def format_size(n: float) -> str:
    """Bytes in decimal units, three figures: ``745 GB``, ``12.3 MB``."""
    for unit, f in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= f:
            return f"{n / f:.3g} {unit}"
    return f"{int(n)} bytes"


@dataclass
class RunEstimate:
    """The estimate of one ``run``: files (bytes on disk) and memory (bytes), with the parts."""

    disk: float = 0.0
    memory: float = 0.0
    parts: list = field(default_factory=list)  # (what, bytes) of the files
    knowledge: float = 0.0  # bytes of the memory that the links and estimators keep (their schedule and rings)

    def describe(self) -> str:
        """The estimate in words, one ``WHAT SIZE`` per output, joined by ``; ``."""
        return "; ".join(f"{what} {format_size(b)}" for what, b in self.parts)


def knowledge_columns(scn) -> int:
    """The CSV columns a run's links and estimators add (:mod:`fwformation.sim.knowledge`): each
    parent's data age and ``link_down`` with links, the estimates' two errors with sensors, the
    perceived slot errors with either; 0 without both."""
    if scn.links is None and scn.sensors is None:
        return 0
    cols = 2
    if scn.links is not None:
        cols += max(1, max(len(p) for p in scn.dag.parents)) + 1
    if scn.sensors is not None:
        cols += 2
    return cols


def knowledge_bytes(scn, chunk_steps: int) -> float:
    """Peak memory of a run's links and estimators (:class:`fwformation.sim.knowledge.Knowledge`), bytes.

    Parameters
    ----------
    scn : Scenario
    chunk_steps : int
        Steps per chunk of the recording (its recording block is a ring of them).

    Returns
    -------
    float
        The link schedule, drawn for the whole run before it starts: every step's newest message of
        every edge (8 bytes per (step, edge), twice while it is built), the fallback flags (1 per
        (step, agent)), every message's send and delivery step (16 bytes) and its three uniform
        deviates while drawn (24); the message ring, the views; the GNSS filter's gains and fix
        times (128 bytes a fix); the recording block (4 planes of ``chunk_steps`` x N) and a chunk of
        the link columns as handed over. 0 without links and sensors.
    """
    if scn.links is None and scn.sensors is None:
        return 0.0
    n, steps, dt = scn.dag.n, scn.n_steps + 1, scn.dt_s
    E = sum(len(p) for p in scn.dag.parents)
    M = max(1, max(len(p) for p in scn.dag.parents))
    C = max(1, min(steps, int(chunk_steps)))
    total = 4.0 * 8 * C * n
    if scn.links is not None:
        msgs = 0.0
        ring = 2
        for prm in scn.links.edges:
            rate = prm.rate_hz if prm.rate_hz is not None else 1.0 / dt
            msgs += steps * dt * rate + 1
            ring = max(ring, math.ceil((prm.latency_s + prm.jitter_s) / dt) + 2)
        total += 2 * 8.0 * steps * (E + 1) + steps * n + msgs * (16 + 24)
        total += 8.0 * ring * n * 18 + 8.0 * E * 32 + 8.0 * (M + 1) * C * n
    if scn.sensors is not None and scn.sensors.gnss is not None:
        fixes = steps * dt * scn.sensors.gnss.rate_hz + 1
        total += 128.0 * fixes + 8.0 * n * 40
    return total


def estimate_run(scn, extra_columns: dict, acmi_rate_hz: float | None = None, plots: bool = True,
                 thin_budget: int = 250_000, chunk_rows: int = 16384) -> RunEstimate:
    """The files and memory of a run, estimated before it starts.

    Parameters
    ----------
    scn : Scenario
    extra_columns : dict of str -> int
        The backends that will run and the extra CSV columns each writes (jsbsim: 11).
    acmi_rate_hz : float, optional
        Frames per second of an ACMI file, if one is written.
    plots : bool
        Whether the figures are drawn.
    thin_budget, chunk_rows : int
        The recorder's bounds (:mod:`fwformation.sim.recorder`).

    Returns
    -------
    RunEstimate
        ``disk`` and ``memory`` in bytes, ``parts`` the files.
    """
    n = scn.dag.n
    steps = scn.n_steps + 1
    rows = steps * n
    id_len = sum(len(a.id) for a in scn.agents) / max(n, 1)
    t_len = len(f"{scn.duration_s:.6f}")
    est = RunEstimate()
    know = knowledge_columns(scn)
    if know:  # the links' and estimators' columns, on every backend's CSV, and their arrays
        est.knowledge = knowledge_bytes(scn, chunk_rows // max(n, 1))
        est.memory += est.knowledge
    for name, extra in extra_columns.items():
        extra += know
        per_row = t_len + 1 + id_len + 1 + (_BASE_COLUMNS + extra) * _BYTES_PER_NUMBER
        size = rows * per_row
        est.parts.append((f"{name}.csv ({rows:.3g} rows of ~{per_row:.0f} bytes)", size))
        est.disk += size
        flown = n if name == "jsbsim" else 0
        est.memory += 8.0 * rows + min(rows, chunk_rows) * (25 + extra) * 8 + min(rows, thin_budget) * 200 \
            + flown * _AIRCRAFT_BYTES
    if acmi_rate_hz:
        frames = min(steps, scn.duration_s * acmi_rate_hz + 2)
        size = frames * n * _ACMI_BYTES_PER_OBJECT
        est.parts.append(("ACMI", size))
        est.disk += size
    if plots:
        est.parts.append(("figures", _PLOTS_BYTES))
        est.disk += _PLOTS_BYTES
    return est


def check_budget(est: RunEstimate, max_output: int, max_memory: int) -> None:
    """Refuse (InputError, with the numbers) an estimate beyond a limit."""
    over = []
    if est.disk > max_output:
        over.append(f"about {format_size(est.disk)} of files ({est.describe()}), over --max-output {format_size(max_output)}")
    if est.memory > max_memory:
        why = ("the links' and sensors' schedules and delay rings: see links.latency_s, jitter_s, rate_hz and "
               "sensors.gnss.rate_hz" if est.knowledge > 0.5 * est.memory else "the recording")
        over.append(f"about {format_size(est.memory)} of memory for {why}, over --max-memory {format_size(max_memory)}")
    if over:
        raise InputError("the run would write " + " and keep ".join(over) + "; shorten it (--duration) or raise the limit")


def warn_free_space(est: RunEstimate, where) -> None:
    """A warning when the file system of ``where`` has less free space than the estimate's files (called once the
    output directory is the run's: an input error found before that is the only line printed)."""
    try:
        free = shutil.disk_usage(where).free
    except OSError:
        return
    if est.disk > free:
        import logging

        logging.getLogger(__name__).warning(
            "%s: the outputs need about %s, the file system has %s free: the run ends where the disk fills (exit 3)",
            where, format_size(est.disk), format_size(free))
