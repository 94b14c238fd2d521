"""Setpoints for every vehicle, one :class:`~fwformation.io.mavlink.VehicleLink` each: the streamer
(rates, pacing, heartbeats, takeover, the ``setpoints.csv`` record) and the session ``fwformation run``
sets up from its MAVLink flags (:mod:`fwformation.cli.mavlink_setup`). What is sent, and when, is in
:mod:`fwformation.io.mavlink`'s docstring.
"""

from __future__ import annotations

import logging
import math
import time

import numpy as np

from fwformation.io.mavlink import COMPONENT_ID, PEER_LOST_S, MavlinkError, time_boot_ms

__all__ = ["SENT_COLUMNS", "Streamer", "frame_inputs", "MavlinkSession"]

log = logging.getLogger(__name__)

SENT_COLUMNS = ("t", "agent", "sysid", "time_boot_ms", "type_mask", "body_roll_rate", "body_pitch_rate", "body_yaw_rate",
                "thrust", "q_w", "q_x", "q_y", "q_z", "speed_cmd")


class Streamer:
    """Setpoints for every vehicle from the controller's commands; heartbeats; optional takeover.

    Used by ``fwformation run --mavlink`` (as ``simulate``'s ``on_step``
    observer) and by the mavlink backend (from its ``step``). ``sent`` keeps
    one row per setpoint (``SENT_COLUMNS``) for ``mavlink.csv``.
    """

    def __init__(self, links, profile: str, rate_hz: float, dt_s: float, realtime: bool = False, takeover: bool = False):
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise MavlinkError(f"--mavlink-rate: must be a positive number of Hz, got {rate_hz:g}")
        if rate_hz > 1.0 / dt_s + 1e-9:
            raise MavlinkError(f"--mavlink-rate: {rate_hz:g} Hz is above the control rate 1/dt = {1.0 / dt_s:g} Hz "
                               "(the commands change once a control step)")
        if profile == "px4" and rate_hz <= 2.0 and links:
            log.warning("--mavlink-rate %g Hz: PX4 leaves offboard when the setpoints come at 2 Hz or less", rate_hz)
        if profile == "ardupilot" and rate_hz < 2.0 and links:
            log.warning("--mavlink-rate %g Hz: ArduPlane drops a SET_ATTITUDE_TARGET 3 s after it came; send faster", rate_hz)
        self.links = list(links)
        self.profile = profile
        self.period = 1.0 / rate_hz
        self.dt = dt_s
        self.realtime = realtime
        self.takeover = takeover
        self.next_sp = 0.0
        self.next_hb = 0.0
        self.wall0 = None
        self.sent = []
        self.n_heartbeats = 0
        self.last_t = None

    # pacing
    def pace(self, t: float) -> None:
        """With realtime, wait until the wall clock reaches simulation time t."""
        if not self.realtime:
            return
        now = time.monotonic()
        if self.wall0 is None:
            self.wall0 = now - t
            return
        delay = self.wall0 + t - now
        if delay > 0:
            time.sleep(delay)
        elif delay < -0.5:  # fell behind (a slow step): do not try to catch up in a burst
            log.warning("realtime: %.2f s behind the wall clock at t = %.2f s; resynchronising", -delay, t)
            self.wall0 = now - t

    def poll(self) -> None:
        """Drain every link and warn (once, until it is back) when an autopilot's HEARTBEAT has not been heard for ``PEER_LOST_S``."""
        now = time.monotonic()
        for ln in self.links:
            ln.poll(now)
            if ln.peer_heartbeat_wall is not None and now - ln.peer_heartbeat_wall > PEER_LOST_S and not ln.peer_lost_warned:
                log.warning("%s: no HEARTBEAT from the autopilot for %.0f s", ln, PEER_LOST_S)
                ln.peer_lost_warned = True

    def wait_for_peers(self, timeout_s: float) -> None:
        """Adopt system ids from the autopilots' heartbeats (links without a given id), bounded by timeout_s."""
        todo = [ln for ln in self.links if ln.sysid is None]
        deadline = time.monotonic() + timeout_s
        while todo and time.monotonic() < deadline:
            for ln in todo:
                if ln.url.scheme != "udpin" and ln.peer_heartbeat is None:
                    ln.heartbeat()  # a udpout/tcp peer may answer only once it has heard us
            time.sleep(0.05)
            self.poll()
            todo = [ln for ln in todo if ln.sysid is None]
        for ln in todo:
            ln.set_sysid(ln.index + 1)
            log.warning("%s: no autopilot HEARTBEAT within %g s; using system id %d (give --mavlink-sysid to choose)",
                        ln.url, timeout_s, ln.sysid)

    def step(self, t: float, cmds, frames, speeds, climb_sins, alphas=None, headings=None) -> None:
        """Send what is due at simulation time t: setpoints at the rate, heartbeats at 1 Hz, takeover.

        ``cmds`` (N, 6) the commands of this step; ``frames`` (N, 3, 3) the
        controlled frames; ``speeds`` (N,) measured airspeeds; ``climb_sins`` (N,)
        sine of the climb angle; ``alphas``/``headings`` (N,) or None.
        """
        self.pace(t)
        self.poll()
        dt = self.dt if self.last_t is None else max(t - self.last_t, 0.0)
        self.last_t = t
        if t + 1e-9 >= self.next_hb:
            for ln in self.links:
                ln.heartbeat()
            self.n_heartbeats += 1
            self.next_hb += 1.0
            while self.next_hb <= t:
                self.next_hb += 1.0
        due = t + 1e-9 >= self.next_sp
        for i, ln in enumerate(self.links):
            c = cmds[i]
            v_meas = float(speeds[i]) if speeds is not None and math.isfinite(speeds[i]) else float(c[3])
            alpha = 0.0 if alphas is None or not math.isfinite(alphas[i]) else float(alphas[i])
            head = None if headings is None or not math.isfinite(headings[i]) else float(headings[i])
            if ln.form == "rates":
                thrust = ln.throttle.update(float(c[3]), v_meas, float(climb_sins[i]), dt)
                if due:
                    ln.send_rates(t, c[:3], thrust)
                    self.sent.append((t, ln.agent, ln.sysid, time_boot_ms(t), ln.mask, float(c[0]), float(c[1]), float(c[2]),
                                      thrust, 1.0, 0.0, 0.0, 0.0, float("nan")))
            else:
                # the yaw in q: PX4 ignores it (present heading, as MAVLink means it); ArduPlane would fly it as a
                # rudder command where the mask lets it read the yaw: 0 = neutral rudder
                yaw = head if ln.yaw_in_q == "heading" else 0.0
                q, _, _, _ = ln.att.update(c[:3], frames[i], v_meas, dt, alpha, yaw)
                speed_sent = False
                if ln.mask & 0x40:  # thrust ignored: the autopilot's own speed loop, told the speed
                    thrust = 0.0
                    speed_sent = ln.maybe_speed(t, float(c[3]))
                else:
                    thrust = ln.throttle.update(float(c[3]), v_meas, float(climb_sins[i]), dt)
                if due:
                    ln.send_attitude(t, q, thrust)
                    self.sent.append((t, ln.agent, ln.sysid, time_boot_ms(t), ln.mask, 0.0, 0.0, 0.0, thrust,
                                      q[0], q[1], q[2], q[3], ln.last_speed[1] if speed_sent else float("nan")))
            if due and ln.stream_t0 is None:
                ln.stream_t0 = t
            if self.takeover:
                what = ln.takeover_step(t)
                if what:
                    log.info("%s: takeover: %s request %d", ln, what, ln.takeover_tries)
        if due:
            self.next_sp += self.period
            if self.next_sp <= t:  # never more than one setpoint a step
                self.next_sp = t + self.period * (1 - 1e-6)

    def write_csv(self, path) -> None:
        """``setpoints.csv``: one row per setpoint sent (atomically, through a per-process temporary name)."""
        from fwformation.config.userdata import csv_text
        from fwformation.io.report import write_text_atomic

        lines = [",".join(SENT_COLUMNS)]
        lines += [f"{row[0]:.6f},{csv_text(row[1])},{row[2]},{row[3]},{row[4]}," + ",".join(f"{x:.9g}" for x in row[5:])
                  for row in self.sent]
        write_text_atomic(path, "\n".join(lines) + "\n")

    def close(self) -> None:
        """Close every link."""
        for ln in self.links:
            ln.close()


def frame_inputs(state, n: int, cmd):
    """From a BackendState: (frames, airspeeds, climb sines, alphas, headings) for :meth:`Streamer.step`."""
    g = state.g
    frames = g[:, :3, :3]
    ex = state.extras or {}
    speeds = np.asarray(ex.get("airspeed_mps", cmd[:, 3]), dtype=float)
    climb = -frames[:, 2, 0]
    alphas = headings = None
    if "body_pitch" in ex:
        alphas = np.asarray(ex["body_pitch"], dtype=float) + np.arcsin(np.clip(frames[:, 2, 0], -1, 1))
        headings = np.asarray(ex["body_yaw"], dtype=float)
    return frames, speeds, climb, alphas, headings


# ------------------------------------------------------------------ the CLI's entry
class MavlinkSession:
    """What ``fwformation run`` sets up from its MAVLink flags (see :func:`setup`)."""

    def __init__(self, scn, streamer, links, backend_options, realtime, timeout_s, profile, rate_hz):
        self.scn = scn
        self.streamer = streamer
        self.links = links
        self.backend_options = backend_options
        self.realtime = realtime
        self.timeout_s = timeout_s
        self.profile = profile
        self.rate_hz = rate_hz
        self._waited = False

    def prepare(self) -> None:
        """Before an output run: adopt system ids from the peers' heartbeats (bounded wait)."""
        if self.links and not self._waited:
            self._waited = True
            if any(ln.sysid is None for ln in self.links):
                self.streamer.wait_for_peers(min(self.timeout_s, 3.0))
            for ln in self.links:
                if ln.url.scheme == "udpin" and not ln.conn.clients:
                    log.warning("%s: no peer has sent anything to this listening link yet; setpoints go out once one does", ln)

    def on_step(self, k, t, state, out) -> None:
        """``simulate``'s observer: pace (``--realtime``) and stream the commands of step k."""
        if k == 0:  # a new run (--backend both --realtime runs two): its t = 0 is now
            self.streamer.wall0 = None
        if not self.links:  # --realtime alone
            self.streamer.pace(float(t))
            return
        cmd = out.cmd
        frames, speeds, climb, alphas, headings = frame_inputs(state, len(cmd), cmd)
        self.streamer.step(float(t), cmd, frames, speeds, climb, alphas, headings)

    def summary(self) -> dict:
        """The ``summary.json`` entry: profile, form, links, setpoints sent; the closed loop's anchor, clock, fleet."""
        opts = self.backend_options
        s = {
            "profile": self.profile,
            "setpoint_form": self.links[0].form if self.links else None,
            "type_mask": self.links[0].mask if self.links else None,
            "rate_hz": self.rate_hz,
            "realtime": self.realtime,
            "signed": bool(self.links and self.links[0].signing_key is not None),
            "links": [{"agent": ln.agent, "url": str(ln.url), "system_id": ln.sysid, "component_id": COMPONENT_ID}
                      for ln in self.links],
            "setpoints_sent": len(self.streamer.sent),
        }
        if opts is not None:
            s.update({"anchor": getattr(self.streamer, "anchor", None), "lost": getattr(self.streamer, "lost", None),
                      "clock": opts.get("clock", "vehicle"), "clock_lag_max_s": getattr(self.streamer, "clock_lag_max_s", None),
                      "clock_skew_max_s": getattr(self.streamer, "clock_skew_max_s", None),
                      "clock_stalls": getattr(self.streamer, "clock_stalls", 0)})
            if opts.get("fleet") is not None:
                s["sitl"] = opts["fleet"].summary()
        return s

    def finish(self, out_dir) -> dict:
        """Write ``setpoints.csv`` and close the links (and stop a SITL fleet); the ``summary.json`` entry."""
        if self.backend_options is not None and self.backend_options.get("fleet") is not None:
            self.backend_options["fleet"].stop()
        s = self.summary()
        if self.links:
            self.streamer.write_csv(out_dir / "setpoints.csv")
            s["csv"] = "setpoints.csv"
        self.close()
        return s

    def close(self) -> None:
        """Close the links and stop a SITL fleet (idempotent)."""
        if self.backend_options is not None and self.backend_options.get("fleet") is not None:
            self.backend_options["fleet"].stop()
        if self.streamer is not None:
            self.streamer.close()
