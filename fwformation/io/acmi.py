"""Tacview export: a run's trajectories as ACMI 2.2 text (``.acmi``).

The format (Tacview's "Technical Reference - ACMI flight recordings 2.2"):
two header lines ``FileType=text/acmi/tacview`` and ``FileVersion=2.2``;
global properties on object ``0`` (``0,ReferenceTime=...Z``, ``0,Title=...``);
``#<seconds>`` lines opening a time frame relative to ``ReferenceTime``; object
lines ``<hex id>,T=...,Name=...`` with ids in hexadecimal without prefix or
leading zeros. Text values escape commas as ``\\,``. All units are metric,
angles in degrees.

Each aircraft is written in the transform notation for "complex objects in a
spherical world", ``T=Longitude|Latitude|Altitude|Roll|Pitch|Yaw``: longitude
and latitude in degrees (north and east positive), altitude in metres, roll
positive right wing down, pitch positive nose up, yaw clockwise from north.
These are the paper's Euler angles of the NED frame (``R = Rz(psi) Ry(theta)
Rx(phi)``) in degrees, yaw in [0, 360).

Geography. The simulation's NED frame is placed at a reference point (the
origin, default :data:`DEFAULT_ORIGIN`, PX4's default SITL home near Zurich)
and positions go through :func:`fwformation.geometry.frames.ned_to_geodetic` (WGS-84).
The origin's altitude is taken as MSL and the geoid's local undulation as
constant, so altitudes are MSL to within the geoid's variation over the flight
(centimetres over a few km). Attitudes stay relative to the origin's NED axes;
the meridian convergence this neglects is ``d_lon sin(lat)``, about 0.01 deg
per km of east-west travel at 47 deg N.

Frames are thinned to ``rate_hz`` (default 10 Hz, always including the first
and last recorded step); every frame carries every aircraft's full transform.
A run that ended early (fault, Ctrl-C) is written up to its last step, with
a bookmark event saying why.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np

from fwformation import __version__ as version
from fwformation.geometry.frames import R_to_euler, ned_to_geodetic
from fwformation.io.report import write_text_atomic

__all__ = ["DEFAULT_ORIGIN", "DEFAULT_REFERENCE_TIME", "parse_origin", "object_id", "acmi_text", "write_acmi", "AcmiSink"]

log = logging.getLogger(__name__)

#: (latitude deg, longitude deg, altitude m MSL) of the NED origin: PX4's default SITL home
from fwformation.constants import DEFAULT_ORIGIN  # noqa: E402  - the one origin of every backend
#: the recording's base time (UTC); fixed so that the same run gives the same file
DEFAULT_REFERENCE_TIME = "2024-06-21T10:00:00Z"

LEADER_COLOR = "Blue"
FOLLOWER_COLOR = "Green"


def parse_origin(text: str) -> tuple[float, float, float]:
    """``"LAT,LON,ALT"`` (degrees, degrees, metres) -> a tuple; ValueError with the reason."""
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) != 3:
        raise ValueError(f"expected LAT,LON,ALT (degrees, degrees, metres), got {text!r}")
    try:
        lat, lon, alt = (float(p) for p in parts)
    except ValueError:
        raise ValueError(f"expected three numbers LAT,LON,ALT, got {text!r}") from None
    if not all(math.isfinite(x) for x in (lat, lon, alt)):
        raise ValueError(f"LAT,LON,ALT must be finite, got {text!r}")
    if not -89.0 <= lat <= 89.0:  # the NED frame is singular at the poles
        raise ValueError(f"latitude must be within [-89, 89] degrees, got {lat:g}")
    if not -180.0 <= lon <= 180.0:
        raise ValueError(f"longitude must be within [-180, 180] degrees, got {lon:g}")
    return lat, lon, alt


def object_id(k: int) -> str:
    """The ACMI object id of agent ``k``: hexadecimal, no prefix or leading zeros, never 0."""
    return f"{0xA000 + k:x}"


def _escape(text: str) -> str:
    """A text property value on one line, its commas escaped."""
    return " ".join(str(text).splitlines()).replace(",", "\\,")


def _num(x: float, digits: int) -> str:
    s = f"{x:.{digits}f}"
    if "." in s:
        s = s.rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def frame_indices(t: np.ndarray, rate_hz: float) -> np.ndarray:
    """The recorded steps kept at about ``rate_hz``: a fixed stride, first and last included."""
    n = len(t)
    if n == 0:
        return np.zeros(0, dtype=int)
    if n == 1:
        return np.zeros(1, dtype=int)
    stride = _stride(rate_hz, float(t[1] - t[0]), n)
    idx = np.arange(0, n, stride)
    if idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    return idx


def _stride(rate_hz: float, dt: float, n: int) -> int:
    """Steps between frames at ``rate_hz`` (at least 1, at most ``n``: a tiny rate keeps the first and last)."""
    if not dt > 0:
        return 1
    x = 1.0 / (rate_hz * dt)
    return max(1, min(int(n), int(round(x)) if math.isfinite(x) else int(n)))


def acmi_text(rec, *, origin=DEFAULT_ORIGIN, rate_hz: float = 10.0, title: str | None = None,
              reference_time: str = DEFAULT_REFERENCE_TIME) -> str:
    """A :class:`~fwformation.sim.types.Recording` as ACMI 2.2 text.

    Parameters
    ----------
    rec : Recording
        ``g`` (T, N, 4, 4) NED configurations at times ``t``; agent ``rec.root`` is the leader.
    origin : (lat_deg, lon_deg, alt_m)
        Where the NED frame's origin is on the globe.
    rate_hz : float
        Frames per second to keep (at most one per recorded step).
    title : str, optional
        The recording's title (the scenario's name).
    reference_time : str
        ISO 8601 UTC time of t = 0.
    """
    from fwformation.sim.recorder import RunEnd, RunMeta

    buf = _TextBuffer()
    sink = AcmiSink(buf, origin=origin, rate_hz=rate_hz, title=title, reference_time=reference_time)
    n = rec.n_rows
    dt = float(rec.t[1] - rec.t[0]) if n > 1 else 0.0
    sink.open(RunMeta(rec.backend, tuple(rec.ids), int(rec.root), (), dt, max(n - 1, 0)))
    if n:
        sink.write(rec, 0)
    sink.close(RunEnd(rec.status, rec.message, rec.fault_agent, rec.fault_time_s, rec.wall_s, n))
    return buf.text()


class _TextBuffer:
    """AppendFile's interface over a list of bytes (for :func:`acmi_text`)."""

    def __init__(self):
        self.parts = []

    def append(self, data: bytes) -> None:
        self.parts.append(data)

    def commit(self) -> None:
        pass

    def discard(self) -> None:
        pass

    def text(self) -> str:
        return b"".join(self.parts).decode("utf-8")


class AcmiSink:
    """The ACMI file of a run, written as the run goes (a :class:`fwformation.sim.recorder.Recorder` sink).

    ``out`` is an :class:`~fwformation.sim.recorder.AppendFile` (or anything with
    ``append(bytes)``/``commit()``/``discard()``). Frames are the steps ``0, s, 2s, ...``
    (``s`` from ``rate_hz``) and the last step, exactly as :func:`acmi_text` writes them for
    the whole recording; a run that did not end ``ok`` gets its bookmark.
    """

    def __init__(self, out, *, origin=DEFAULT_ORIGIN, rate_hz: float = 10.0, title: str | None = None,
                 reference_time: str = DEFAULT_REFERENCE_TIME):
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise ValueError(f"rate_hz must be positive, got {rate_hz!r}")
        self.out = out
        self.origin = tuple(float(x) for x in origin)
        self.rate_hz = float(rate_hz)
        self.title = title
        self.reference_time = reference_time
        self.failed = False

    def _emit(self, lines) -> None:
        if self.failed or not lines:
            return
        from fwformation.errors import OutputError

        try:
            self.out.append(("\n".join(lines) + "\n").encode("utf-8"))
        except OutputError:
            self.failed = True  # the file keeps its complete lines; the CSV decides how the run ends
            raise

    def open(self, meta) -> None:
        """Write the ACMI header (file type, reference time, origin as deg/m, title) and the objects' declarations for the run ``meta``."""
        lat0, lon0, alt0 = self.origin
        title = self.title
        self.meta = meta
        lines = [
            "FileType=text/acmi/tacview",
            "FileVersion=2.2",
            f"0,ReferenceTime={self.reference_time}",
            f"0,DataSource={_escape('fwformation ' + str(version))}",
            f"0,DataRecorder={_escape('fwformation ' + str(version))}",
        ]
        if title:
            lines.append(f"0,Title={_escape(title)}")
        lines.append(f"0,Comments={_escape(f'NED origin at lat {lat0:g} deg, lon {lon0:g} deg, alt {alt0:g} m; backend {meta.backend}')}")
        self._emit(lines)
        self.stride = _stride(self.rate_hz, meta.dt_s, meta.n_steps + 1)
        self.ids = [object_id(k) for k in range(len(meta.ids))]
        self.static = [
            f",Name={_escape(aid)},CallSign={_escape(aid)},Type=Air+FixedWing,"
            f"Color={LEADER_COLOR if k == meta.root else FOLLOWER_COLOR}" + (f",Group={_escape(title)}" if title else "")
            for k, aid in enumerate(meta.ids)
        ]
        self.frames = 0
        self.last_label = None
        self.pending = None  # (t, g) of the latest step when it was not a frame
        self.rows = 0

    def _frames(self, t, g) -> list:
        lat0, lon0, alt0 = self.origin
        llh = ned_to_geodetic(g[..., :3, 3], math.radians(lat0), math.radians(lon0), alt0)
        eul = np.degrees(R_to_euler(g[..., :3, :3]))
        eul[..., 2] = np.mod(eul[..., 2], 360.0)
        lat = np.degrees(llh[..., 0])
        lon = np.degrees(llh[..., 1])
        alt = llh[..., 2]
        lines = []
        for f in range(len(t)):
            label = _num(float(t[f]), 6)
            first = self.frames == 0
            self.frames += 1
            if label == self.last_label:  # a rate above the time resolution: keep one frame per label
                continue
            self.last_label = label
            lines.append(f"#{label}")
            for k in range(len(self.ids)):
                e = eul[f, k]
                lines.append(
                    f"{self.ids[k]},T={_num(lon[f, k], 7)}|{_num(lat[f, k], 7)}|{_num(alt[f, k], 2)}"
                    f"|{_num(e[0], 2)}|{_num(e[1], 2)}|{_num(e[2], 2)}"
                    + (self.static[k] if first else "")
                )
        return lines

    def write(self, chunk, row0: int) -> None:
        """Append the frames of ``chunk`` (steps ``row0`` on) kept by the sink's stride.

        Raises
        ------
        OutputError
            When the file cannot be written (the file keeps its complete lines).
        """
        m = len(chunk.t)
        if m == 0 or self.failed:
            return
        idx = np.arange((-row0) % self.stride, m, self.stride)
        self.rows = row0 + m
        last_is_frame = (row0 + m - 1) % self.stride == 0
        self.pending = None if last_is_frame else (np.array(chunk.t[-1:]), np.array(chunk.g[-1:]))
        if len(idx):
            self._emit(self._frames(chunk.t[idx], np.asarray(chunk.g)[idx]))

    def close(self, end) -> None:
        """Write the last step if the stride skipped it and, for a run that did not end ok, an event naming why (``end``: a :class:`~fwformation.sim.recorder.RunEnd`); then commit the file. Raises OutputError on a write failure."""
        try:
            lines = []
            if self.pending is not None:
                lines += self._frames(*self.pending)
                self.pending = None
            if self.rows and end.status != "ok":
                what = f"{end.status}: {end.message}" + (f" ({end.fault_agent})" if end.fault_agent else "")
                lines.append(f"0,Event=Bookmark|{_escape(what)}")
            self._emit(lines)
        finally:
            self.out.commit()


def write_acmi(rec, path, **options) -> Path:
    """Write :func:`acmi_text` of ``rec`` to ``path`` (atomically: complete or absent)."""
    path = Path(path)
    text = acmi_text(rec, **options)
    write_text_atomic(path, text)
    log.info("wrote %s (%d lines)", path, text.count("\n"))
    return path
