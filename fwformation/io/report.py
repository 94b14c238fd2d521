"""Run outputs: the long-format CSV, the metrics, ``summary.json``.

The CSV is written as the run goes (:class:`CsvSink`, a sink of
:class:`fwformation.sim.recorder.Recorder`) under a temporary name unique to the
process and renamed into place when the run ends, whatever ended it; the
other files are written whole through a unique temporary name and renamed
(:func:`write_text_atomic`), so a file under its final name is complete;
``summary.json`` is written last and says whether the run ended normally
(``status``), and if not when, why and to whom. Agent ids go into CSV cells
through :func:`fwformation.config.userdata.csv_text` (quoted when they need it; the
id rules make that never).

CSV columns (one row per step and agent; NED metres, radians, m/s):

``t,agent,x,y,z,roll,pitch,yaw,cmd_wx,cmd_wy,cmd_wz,cmd_v,pos_err_m,att_err_rad``
    the controlled frame's position and Euler angles (paper eq. 7), the
    commands after saturation, and the errors against the desired slot
    ``g_G g_bar``: ``pos_err_m = |p_i - (p_G + R_G p_bar)|``,
    ``att_err_rad = |log(R_bar^T R_G^T R_i)|`` (the root's against the reference);
``saturated``
    1 where a bound was active;
``rel_roll,rel_pitch,rel_yaw,rel_x,rel_y,rel_z``
    the agent's configuration in the root's body frame (what the paper's
    Figures 6 and 7 plot);
then any backend-specific columns, and with links or sensors
(:mod:`fwformation.sim.knowledge`) ``parentJ_age_s`` (the age of the data from the
J-th listed parent, s), ``link_down`` (1 while on the fallback),
``est_pos_err_m``, ``est_att_err_rad`` (the own-state estimate's errors) and
``pos_err_seen_m``, ``att_err_seen_rad`` (the slot errors the controller saw);
``pos_err_m`` and ``att_err_rad`` are then against the true states.
"""

from __future__ import annotations

import json
import logging
import math
import os
from pathlib import Path

import numpy as np

from fwformation.config.userdata import csv_text
from fwformation.errors import OutputError, OutputFull
from fwformation.sim.recorder import AppendFile, MetricsSink, RunMeta, Sink, metrics_of

log = logging.getLogger(__name__)

__all__ = ["CSV_HEADER", "CsvSink", "write_csv", "csv_rows", "follower_metrics", "write_text_atomic", "write_json_atomic",
           "summary_entry", "write_comparison", "Reservation"]

CSV_HEADER = (
    "t,agent,x,y,z,roll,pitch,yaw,cmd_wx,cmd_wy,cmd_wz,cmd_v,pos_err_m,att_err_rad,"
    "saturated,rel_roll,rel_pitch,rel_yaw,rel_x,rel_y,rel_z"
)


def csv_rows(chunk, quoted_ids) -> str:
    """The CSV lines of a recording's rows (``quoted_ids``: the CSV cell of each agent's id)."""
    T, N = len(chunk.t), len(chunk.ids)
    if T == 0:
        return ""
    eul = chunk.euler()
    rel_e, rel_p = chunk.relative_to_root()
    cols = [
        np.repeat(chunk.t, N)[:, None],
        chunk.g[..., :3, 3].reshape(T * N, 3),
        eul.reshape(T * N, 3),
        chunk.cmd[..., :4].reshape(T * N, 4),
        chunk.pos_err_m.reshape(T * N, 1),
        chunk.att_err_rad.reshape(T * N, 1),
        chunk.active.reshape(T * N, 1).astype(float),
        rel_e.reshape(T * N, 3),
        rel_p.reshape(T * N, 3),
    ]
    for name in chunk.extras:  # in the backend's order (jsbsim: body attitude, airspeed, alpha, ...)
        cols.append(chunk.extras[name].reshape(T * N, 1))
    data = np.hstack(cols)
    agents = quoted_ids * T
    num_fmt = ",".join(["%.9g"] * (data.shape[1] - 1))
    heads = [f"{t:.6f},{a}," for t, a in zip(data[:, 0].tolist(), agents)]
    rest = [num_fmt % tuple(row) for row in data[:, 1:].tolist()]
    return "".join(a + b + "\n" for a, b in zip(heads, rest))


class CsvSink(Sink):
    """The long-format CSV of a run, appended chunk by chunk (see the module docstring).

    On a full disk the file is cut back to its last complete step (every
    agent's row of that step) and :class:`~fwformation.errors.OutputFull`
    says how many steps of the chunk it holds; the file is still renamed
    into place when the run ends.
    """

    def __init__(self, path):
        self.path = Path(path)
        self.file = None
        self.rows = 0

    def open(self, meta: RunMeta) -> None:
        """Create the CSV (a temporary name until :meth:`close`) and write its header for the run ``meta``. Raises OutputError if it cannot."""
        self.meta = meta
        self.ids = [csv_text(a) for a in meta.ids]
        self.file = AppendFile(self.path)
        header = CSV_HEADER + "".join(f",{csv_text(n)}" for n in meta.extra_names) + "\n"
        self.file.append(header.encode("utf-8"))

    def write(self, chunk, row0: int) -> None:
        """Append the rows of ``chunk`` (steps ``row0`` on). Raises OutputError (OutputFull keeps the complete rows) when the disk refuses."""
        if len(chunk.t) == 0:
            return
        log.debug("%s: writing steps %d..%d", self.path.name, row0, row0 + len(chunk.t) - 1)
        data = csv_rows(chunk, self.ids).encode("utf-8")
        base = self.file.size
        try:
            self.file.append(data)
        except OutputFull as exc:
            n = len(self.ids)
            lines = data.count(b"\n", 0, exc.written)
            steps = lines // n
            cut = 0
            for _ in range(steps * n):  # to the end of the last complete step
                cut = data.index(b"\n", cut) + 1
            self.file.truncate(base + cut)
            exc.rows = steps
            self.rows += steps
            raise
        self.rows += len(chunk.t)

    def close(self, end) -> None:
        """Commit the file under its final name, whatever ``end`` says (the rows recorded so far stay)."""
        if self.file is not None:
            self.file.commit()


def write_csv(rec, path) -> Path:
    """Write a whole in-memory :class:`~fwformation.sim.types.Recording` as the long-format CSV (atomically)."""
    sink = CsvSink(path)
    sink.open(RunMeta(rec.backend, tuple(rec.ids), int(rec.root), tuple(rec.extras), 0.0, max(rec.n_rows - 1, 0)))
    try:
        sink.write(rec, 0)
    except BaseException:
        sink.file.discard()
        raise
    sink.close(None)
    return Path(path)


def follower_metrics(rec) -> dict:
    """Per-agent metrics: RMS and final errors, time to 1 m, saturated fraction.

    ``pos_err_rms_m`` is over the whole recorded run; ``pos_err_rms_2nd_half_m``
    over its second half (the steady part). Non-finite samples are left out of
    the RMS and the maximum; a final value that is not finite is None, and a
    non-finite sample never counts as below 1 m for ``time_to_1m_s``: a run
    that went NaN reports ``null``, never 0.
    """
    return metrics_of(rec).metrics()


def _f(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def summary_entry(rec, csv_name: str, metrics: MetricsSink | None = None) -> dict:
    """The ``summary.json`` entry of one backend's run.

    ``metrics``: the run's :class:`~fwformation.sim.recorder.MetricsSink` when its
    rows were streamed (``rec`` then carries only the status); default: the
    metrics of ``rec``'s own rows.
    """
    m = metrics if metrics is not None else metrics_of(rec)
    per = m.metrics()
    rows = m.rows
    entry = {
        "status": rec.status,
        "csv": csv_name,
        "wall_s": round(rec.wall_s, 4),
        "t_end_s": float(m.t_last) if rows else 0.0,
        "rows": int(rows * len(m.meta.ids)),
        **dict(getattr(rec, "info", None) or {}),  # e.g. the JSBSim backend's "property_io"
        "followers": {k: v for k, v in per.items() if v["role"] == "follower"},
        "root": {k: v for k, v in per.items() if v["role"] == "root"},
    }
    for group in ("followers", "root"):
        for aid, extra in m.extra_maxima().items():
            if aid in entry[group]:
                entry[group][aid].update(extra)
    if getattr(rec, "knowledge", None) is not None:  # links and estimates (fwformation.sim.knowledge)
        entry.update(rec.knowledge.summary(rows))
    if rec.status != "ok":
        entry["fault"] = {"message": rec.message, "agent": rec.fault_agent, "t_s": rec.fault_time_s}
    return entry


COMPARISON_METRICS = ("pos_err_rms_m", "pos_err_rms_2nd_half_m", "pos_err_final_m", "pos_err_max_m",
                      "att_err_final_deg", "time_to_1m_s", "saturated_frac")


def write_comparison(summary: dict, path) -> dict:
    """``comparison.csv``: one row per follower, kinematic and 6-DOF metrics side by side.

    Returns the headline figures for ``summary.json``: per follower the ratio of
    the whole-run RMS errors (6-DOF / kinematic) and the 6-DOF second-half RMS.
    """
    path = Path(path)
    kin = summary["backends"]["kinematic"]["followers"]
    six = summary["backends"]["jsbsim"]["followers"]
    extra = ("max_bank_deg", "max_load_factor", "max_alpha_deg")
    header = ["agent"] + [f"{b}.{m}" for m in COMPARISON_METRICS for b in ("kinematic", "jsbsim")]
    header += [f"jsbsim.{m}" for m in extra] + ["rms_ratio_jsbsim_over_kinematic"]
    rows, headline = [], {}
    for aid, k in kin.items():
        j = six.get(aid, {})
        ratio = None
        if k.get("pos_err_rms_m") and j.get("pos_err_rms_m") is not None:
            ratio = j["pos_err_rms_m"] / k["pos_err_rms_m"]
        row = [aid] + [x for m in COMPARISON_METRICS for x in (k.get(m), j.get(m))] + [j.get(m) for m in extra] + [ratio]
        rows.append(row)
        headline[aid] = {"rms_ratio_jsbsim_over_kinematic": ratio, "jsbsim_pos_err_rms_2nd_half_m": j.get("pos_err_rms_2nd_half_m"),
                         "kinematic_pos_err_rms_2nd_half_m": k.get("pos_err_rms_2nd_half_m")}
    lines = [",".join(header)]
    for row in rows:
        lines.append(",".join("" if x is None else (f"{x:.9g}" if isinstance(x, float) else csv_text(x)) for x in row))
    write_text_atomic(path, "\n".join(lines) + "\n")
    return {"csv": path.name, "followers": headline}


def write_text_atomic(path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file beside it unique to this process: complete or absent.

    The file gets the mode any new file gets (0666 less the umask). A full
    disk or another write error is an :class:`~fwformation.errors.OutputError`.
    """
    path = Path(path)
    f = AppendFile(path)
    try:
        f.append(text.encode("utf-8"))
    except BaseException:
        f.discard()
        raise
    f.commit()
    return path


def write_json_atomic(obj, path) -> Path:
    """:func:`write_text_atomic` of ``obj`` as indented JSON (no NaN: non-finite numbers must be None)."""
    return write_text_atomic(path, json.dumps(obj, indent=2, sort_keys=False, allow_nan=False) + "\n")


class Reservation:
    """Space for a file written at the very end (``summary.json``), taken before the run.

    A temporary file beside ``path`` is filled with ``nbytes`` spaces; :meth:`write`
    overwrites it in place (no new space needed on a file system that
    overwrites in place, which covers ext4, xfs and tmpfs) and renames it, so
    the summary can still be written when the run has filled the disk. A text
    longer than the reservation is written past it (space permitting).
    """

    def __init__(self, path, nbytes: int):
        self.path = Path(path)
        self.nbytes = int(nbytes)
        self.file = AppendFile(self.path)
        try:
            self.file.append(b" " * self.nbytes)
        except BaseException:
            self.file.discard()
            raise

    def write(self, text: str) -> Path:
        """Write ``text`` over the reserved bytes (past them if longer), then rename the file to its path, which is returned. Raises OutputError (the file discarded) when it cannot."""
        data = text.encode("utf-8")
        os.lseek(self.file.fd, 0, os.SEEK_SET)  # over the reserved bytes first, then past them if longer
        self.file.size = 0
        try:
            self.file.append(data)
        except OutputError:
            self.file.discard()
            raise
        if len(data) < self.nbytes:
            self.file.truncate(len(data))
        return self.file.commit()

    def write_json(self, obj) -> Path:
        """Write ``obj`` as indented JSON (NaN refused: ValueError) with :meth:`write`; returns the path."""
        return self.write(json.dumps(obj, indent=2, sort_keys=False, allow_nan=False) + "\n")

    def discard(self) -> None:
        """Remove the reserved file without writing it."""
        self.file.discard()
