"""``--backend mavlink``: the formation closed over MAVLink, with vehicles this process does not simulate.

Each agent is a vehicle on its own link (``--mavlink``, see
:mod:`fwformation.io.mavlink`): an autopilot SITL (started by us with
``--sitl``, :mod:`fwformation.backends.sitl`), or ``fwformation vehicle``.

Time: the vehicles' clock
    The loop runs on the vehicles' own clocks, their ``time_boot_ms``
    (``--mavlink-clock vehicle``, the default), so a SITL run at K times real
    time (``--sitl-speedup K``) is flown at the same control and setpoint
    rate in its time. At t = 0 each vehicle's clock reading ``c_i(0)`` is
    noted; step ``k`` waits until every vehicle has reported a time
    ``c_i >= c_i(0) + k dt`` (the slowest sets the pace), then the commands of
    ``t_k`` go out as the profile's setpoints (at ``--mavlink-rate``, in that
    time). A vehicle's position is extrapolated with its velocity from its
    message's own time stamp to ``c_i(0) + k dt`` (at most 0.2 s). How far
    the slowest vehicle was ahead of ``t_k`` when step k ran is
    ``clock_lag_s``: a loop that had no CPU for a while falls behind (a
    warning above 1 s; ``summary.json`` ``mavlink.clock_lag_max_s`` and
    ``clock_stalls``) and catches up without waiting, its vehicles meanwhile
    without fresh setpoints (ArduPlane drops them after 3 s of its time);
    beyond 30 s the run ends as a fault. SITL instances run their
    own clocks and drift apart when the machine is short of CPU (PX4's
    lockstep SIH does; ArduPlane catches up): the most any vehicle was ahead
    of the slowest is ``summary.json`` ``mavlink.clock_skew_max_s``, and an
    ahead vehicle's position is extrapolated back by up to 0.5 s. ``--mavlink-clock wall``
    paces the loop to the wall clock instead (the old behaviour).

State from telemetry
    Position and velocity: LOCAL_POSITION_NED (``--mavlink-position local``,
    the default: each vehicle's local frame is taken to be the shared NED
    frame -- true for ``fwformation vehicle``, whose origin is ``--origin``)
    or GLOBAL_POSITION_INT (``global``, always with ``--sitl``: latitude,
    longitude and altitude through WGS-84 ECEF to the shared NED frame about
    the 6-DOF backend's origin, :mod:`fwformation.geometry.frames`; use it for PX4 SITL
    instances, whose local origins differ). Attitude: ATTITUDE_QUATERNION.
    Airspeed: VFR_HUD (else the ground speed).

The controlled frame
    As on the 6-DOF backend's ``path`` inner loop: the flight-path frame, x
    along the velocity, y the previous y turned by the minimal rotation onto
    the new velocity and rolled by the commanded ``omega_x`` (at the start:
    the body y made normal to the velocity). Parents pass on their commands
    (``parent_twist: commanded``).

Anchor
    The vehicles are wherever they are when the run starts. The controller is
    roto-translation invariant, so the backend moves the vehicles' frame once,
    at t = 0, by a translation and a rotation about the vertical that puts the
    root's position and course on the scenario's initial root configuration;
    every position in the CSV is in that scenario frame (``summary.json``,
    ``mavlink.anchor``, has the offset and the rotation). Commands are body
    twists and need no transformation.

Lost vehicles (the policy)
    A vehicle whose HEARTBEAT, position telemetry or clock stops for 3 s of
    its time (3 s / speedup of wall time, at least 1 s) is **lost**, and the
    run ends as a fault naming it (``status: fault``, exit 3, every row up to
    then in the CSV; the stale vehicle is held at its last extrapolated state
    meanwhile). Its children are not re-parented: a formation whose DAG lost a
    node is a different formation, so the run stops instead of flying one
    nobody asked for. The other vehicles stop receiving setpoints:
    ``fwformation vehicle`` then holds wings level at its last speed; PX4 and
    ArduPilot apply their own offboard-loss failsafes -- and SITL instances
    started by us are stopped.
"""

from __future__ import annotations

import logging
import math
import select
import time

import numpy as np

from fwformation.geometry.frames import R_to_euler, ecef_to_ned, euler_to_R, geodetic_to_ecef
from fwformation.geometry.lie import se3_from_rp
from fwformation.io.mavlink import MavlinkError, quat_to_R
from fwformation.errors import SimulationFault
from fwformation.sim.types import BackendState
from fwformation.backends.jsbsim.backend import carry_path_frame
from fwformation.constants import ORIGIN_ALT_M, ORIGIN_LAT_DEG, ORIGIN_LON_DEG

__all__ = ["MavlinkBackend", "LOST_AFTER_S"]

log = logging.getLogger(__name__)

LOST_AFTER_S = 3.0
MAX_EXTRAPOLATION_S = 0.2  # wall clock: a message's age on arrival
MAX_EXTRAPOLATION_VEHICLE_S = 0.5  # vehicle clock: also the drift of one SITL's clock against the slowest one's
MAX_CLOCK_LAG_S = 30.0
WARN_CLOCK_LAG_S = 1.0
EXTRA_COLUMNS = ("body_roll", "body_pitch", "body_yaw", "airspeed_mps", "telemetry_age_s", "clock_lag_s")


class MavlinkBackend:
    """External vehicles over MAVLink (see the module docstring).

    Parameters
    ----------
    streamer : fwformation.io.mavlink_stream.Streamer
        The links and the setpoint stream.
    timeout_s : float
        How long :meth:`connect` waits for every vehicle's telemetry (wall s).
    position : {"local", "global"}
        Where positions come from (LOCAL_POSITION_NED or GLOBAL_POSITION_INT).
    origin : (lat_deg, lon_deg, alt_m)
        The shared NED frame's origin for ``global``.
    lost_after_s : float
        Silence (of the vehicle's time) after which a vehicle is lost.
    clock : {"vehicle", "wall"}
        What paces the loop (see the module docstring).
    fleet : fwformation.backends.sitl.SitlFleet, optional
        SITL instances to start, take off and stop (``--sitl``).
    speedup : float
        How much faster than real time the vehicles run (for the lost-vehicle timeouts).
    """

    name = "mavlink"

    def __init__(self, streamer, timeout_s: float = 10.0, position: str = "local",
                 origin=(ORIGIN_LAT_DEG, ORIGIN_LON_DEG, ORIGIN_ALT_M), lost_after_s: float = LOST_AFTER_S,
                 clock: str = "vehicle", fleet=None, speedup: float = 1.0):
        if position not in ("local", "global"):
            raise ValueError(f"position must be local or global, got {position!r}")
        if clock not in ("vehicle", "wall"):
            raise ValueError(f"clock must be vehicle or wall, got {clock!r}")
        self.streamer = streamer
        self.links = streamer.links
        self.timeout_s = float(timeout_s)
        self.position = position
        self.lat0, self.lon0, self.alt0 = math.radians(origin[0]), math.radians(origin[1]), float(origin[2])
        self.lost_after_s = float(lost_after_s)
        self.clock = clock
        self.fleet = fleet
        self.speedup = float(speedup)
        self.connected = False
        self._pos_type = "LOCAL_POSITION_NED" if position == "local" else "GLOBAL_POSITION_INT"
        self.t0 = None
        self.lag = 0.0
        self._lag_warned = False
        self._lag_new = True

    @property
    def lost_after_wall_s(self) -> float:
        """The silence, in wall seconds, after which a vehicle is lost: ``lost_after_s`` / speedup, at least 1 s."""
        return max(self.lost_after_s / max(self.speedup, 1e-9), min(self.lost_after_s, 1.0))

    # ------------------------------------------------------------ connecting
    def _missing(self, ln) -> list:
        miss = []
        if ln.peer_heartbeat is None:
            miss.append("HEARTBEAT")
        for m in (self._pos_type, "ATTITUDE_QUATERNION"):
            if m not in ln.latest:
                miss.append(m)
        return miss

    def connect(self, scn) -> None:
        """Wait (at most ``timeout_s``) for every vehicle's HEARTBEAT, position and attitude; MavlinkError if not.

        With a SITL fleet nothing happens here: :meth:`start` starts and takes off the instances.
        """
        if self.fleet is not None:
            self._warm_up(scn)
            return
        self._warm_up(scn)
        deadline = time.monotonic() + self.timeout_s
        next_hb = 0.0
        while True:
            now = time.monotonic()
            if now >= next_hb:  # a listening vehicle learns our address from these
                for ln in self.links:
                    ln.heartbeat()
                next_hb = now + 0.5
            self.streamer.poll()
            todo = [(ln, self._missing(ln)) for ln in self.links]
            todo = [(ln, m) for ln, m in todo if m]
            if not todo:
                break
            if now >= deadline:
                ln, miss = todo[0]
                more = f" (and {len(todo) - 1} more vehicle{'s' if len(todo) > 2 else ''})" if len(todo) > 1 else ""
                heard = ""
                if ln.peer_heartbeat is None and ln.sysid_given:
                    heard = f" for system id {ln.sysid}"
                raise MavlinkError(f"--mavlink {ln.url} ({ln.agent}): no {' / '.join(miss)} from the vehicle{heard} "
                                   f"within {self.timeout_s:g} s{more}; is it running on that address?")
            time.sleep(0.02)
        for ln in self.links:
            log.info("%s: vehicle found (type %d, autopilot %d)", ln, ln.peer_heartbeat.type, ln.peer_heartbeat.autopilot)
        ids = [ln.sysid for ln in self.links]
        if len(set(ids)) != len(ids):
            raise MavlinkError(f"--mavlink: two links reach the same system id ({ids}); each agent needs its own vehicle")
        if self.clock == "vehicle":
            self._await_clocks(time.monotonic() + self.timeout_s)
        self.connected = True

    def _await_clocks(self, deadline: float) -> None:
        while any(ln.clock_s is None for ln in self.links):
            if time.monotonic() > deadline:
                ln = next(ln for ln in self.links if ln.clock_s is None)
                raise MavlinkError(f"--mavlink {ln.url} ({ln.agent}): the vehicle's messages carry no time_boot_ms "
                                   "(its clock); use --mavlink-clock wall")
            self.streamer.poll()
            time.sleep(0.01)

    @staticmethod
    def _warm_up(scn) -> None:
        """Compile the controller kernel now (cached by Numba), not in the first real-time step."""
        try:
            from fwformation.formation.ideal import initial_configurations
            from fwformation.formation.controller import make_controller

            ctrl = make_controller(scn)
            ctrl.step(scn.reference.g0, scn.reference.twist(0.0), initial_configurations(scn), None)
        except Exception as exc:  # pragma: no cover - the run itself reports real problems
            log.debug("controller warm-up failed: %s", exc)

    # ------------------------------------------------------------ telemetry
    def _measure(self, now: float, t_target: float | None = None):
        """Per vehicle: position (N,3), velocity (N,3), R_body (N,3,3), airspeed (N,), position age (N,).

        With ``t_target`` (the vehicle clock) the age is of the vehicle's time:
        from its position message's time stamp to ``c_i(0) + t_target``;
        otherwise of the wall clock, from its arrival to ``now``.
        """
        n = len(self.links)
        p = np.zeros((n, 3))
        v = np.zeros((n, 3))
        R = np.zeros((n, 3, 3))
        air = np.zeros(n)
        age = np.zeros(n)
        for i, ln in enumerate(self.links):
            t_pos, m = ln.latest[self._pos_type]
            if self.position == "local":
                pi = np.array([m.x, m.y, m.z], dtype=float)
                vi = np.array([m.vx, m.vy, m.vz], dtype=float)
            else:
                ecef = geodetic_to_ecef(math.radians(m.lat * 1e-7), math.radians(m.lon * 1e-7), m.alt * 1e-3)
                pi = ecef_to_ned(ecef, self.lat0, self.lon0, self.alt0)
                vi = np.array([m.vx, m.vy, m.vz], dtype=float) * 0.01
            if not (np.all(np.isfinite(pi)) and np.all(np.isfinite(vi))):
                self._not_a_state(ln, self._pos_type)
            if t_target is None:
                age[i] = now - t_pos
                lim = MAX_EXTRAPOLATION_S
            else:
                age[i] = self.t0[i] + t_target - m.time_boot_ms / 1000.0
                lim = MAX_EXTRAPOLATION_VEHICLE_S
            p[i] = pi + vi * min(max(age[i], -lim), lim)
            v[i] = vi
            _, a = ln.latest["ATTITUDE_QUATERNION"]
            q = (a.q1, a.q2, a.q3, a.q4)
            try:
                R[i] = quat_to_R(q)
            except ValueError:  # zero or not finite: no attitude to fly on (it was taken as level before)
                R[i] = np.nan
            hud = ln.latest.get("VFR_HUD")
            air[i] = hud[1].airspeed if hud is not None and hud[1].airspeed > 0 else float(np.linalg.norm(vi))
            if not np.all(np.isfinite(R[i])):
                self._not_a_state(ln, "ATTITUDE_QUATERNION", f" (q = {q})")
            if not math.isfinite(air[i]):
                self._not_a_state(ln, "VFR_HUD airspeed")
        return p, v, R, air, age

    @staticmethod
    def _not_a_state(ln, what: str, detail: str = "") -> None:
        """A vehicle's telemetry that is not a state (NaN, inf, a zero quaternion): it would be recorded as data it is
        not, or flown as something it did not say (a zero quaternion was taken as level), so the run ends here as a
        fault naming it, every row so far kept."""
        raise SimulationFault(f"vehicle {ln.agent} (system id {ln.sysid}) sent a {what} that is not finite or not a "
                              f"state{detail}", ln.agent)

    def _check_lost(self, now: float) -> None:
        limit = self.lost_after_wall_s if self.clock == "vehicle" else self.lost_after_s
        for ln in self.links:
            back = getattr(ln, "clock_went_back", None)
            if self.clock == "vehicle" and back is not None:  # the run's clock is the vehicles': it cannot go back
                raise SimulationFault(f"vehicle {ln.agent} (system id {ln.sysid}): its clock (time_boot_ms) went back from "
                                      f"{back[0]:.1f} s to {back[1]:.1f} s (a restart, or a wrap after 49.7 days): the "
                                      "run runs on the vehicles' clocks and ends here", ln.agent)
            ages = {"HEARTBEAT": now - ln.peer_heartbeat_wall, self._pos_type: now - ln.latest[self._pos_type][0]}
            if self.clock == "vehicle" and ln.boot_wall is not None:
                ages["clock (time_boot_ms)"] = now - ln.boot_wall
            what, worst = max(ages.items(), key=lambda kv: kv[1])
            if worst > limit:
                self.streamer.lost = {"agent": ln.agent, "url": str(ln.url), "system_id": ln.sysid, "silent_s": round(worst, 2)}
                raise SimulationFault(f"vehicle lost: no {what} for {worst:.1f} s from system id {ln.sysid} on {ln.url}",
                                      ln.agent)

    def _wait_clocks(self, t_target: float) -> None:
        """Wait until every vehicle's clock has reached ``c_i(0) + t_target`` (checking for lost vehicles)."""
        links = self.links
        while True:
            self.streamer.poll()
            now = time.monotonic()
            ahead = [ln.clock_s - t0 - t_target for ln, t0 in zip(links, self.t0)]
            if min(ahead) >= -1e-4:
                break
            self._check_lost(now)
            socks = [ln.readable_socket for ln in links]
            socks = [s for s in socks if s is not None]
            try:
                select.select(socks, [], [], 0.002) if socks else time.sleep(0.002)
            except (OSError, ValueError):
                time.sleep(0.002)
        self._check_lost(time.monotonic())
        self.lag = max(min(ahead), 0.0)
        st = self.streamer
        st.clock_lag_max_s = max(getattr(st, "clock_lag_max_s", 0.0) or 0.0, round(self.lag, 4))
        st.clock_skew_max_s = max(getattr(st, "clock_skew_max_s", 0.0) or 0.0, round(max(ahead) - min(ahead), 4))
        if self.lag > WARN_CLOCK_LAG_S and not self._lag_warned:
            self._lag_warned = True
            log.warning("the control loop fell %.1f s behind the vehicles' clock at t = %.1f s (it had no CPU for a while?); "
                        "it catches up without waiting, flying the vehicles from telemetry up to %.1f s newer meanwhile",
                        self.lag, t_target, self.lag)
        if self.lag <= WARN_CLOCK_LAG_S / 2:
            self._lag_warned = False
        st.clock_stalls = getattr(st, "clock_stalls", 0) + (1 if self.lag > WARN_CLOCK_LAG_S and self._lag_new else 0)
        self._lag_new = self.lag <= WARN_CLOCK_LAG_S
        if self.lag > MAX_CLOCK_LAG_S:
            ln = links[int(np.argmin(ahead))]
            raise SimulationFault(f"the control loop fell {self.lag:.2f} s behind the vehicles' clock at t = {t_target:.2f} s "
                                  f"(the slowest, {ln.agent}, included): too high a speedup for this machine?", None)

    # ------------------------------------------------------------ the Backend interface
    def start(self, scn, g0) -> BackendState:
        """Connect to the vehicles (launching and taking over a SITL fleet if one is given) and wait until they fly.

        Parameters
        ----------
        scn : Scenario
            The validated scenario.
        g0 : array, shape (N, 4, 4)
            The scenario's initial configurations (the vehicles' own positions are used; these anchor the frame).

        Returns
        -------
        BackendState
            The vehicles' flight-path frames and positions from their telemetry, rotated and shifted so the root
            starts on the scenario's root configuration (the anchor; NED, m), no twists.

        Raises
        ------
        SimulationFault
            When a link cannot connect, no telemetry arrives within the timeout, or a vehicle is not flying.
        """
        if self.fleet is not None:
            self.fleet.launch(self.links)
            self.fleet.take_over()
            self.connected = True
        if not self.connected:
            try:
                self.connect(scn)
            except MavlinkError as exc:
                raise SimulationFault(str(exc)) from None
        self.scn = scn
        self.dt = scn.dt_s
        self.n = scn.dag.n
        self.k = 0
        self.streamer.poll()
        now = time.monotonic()
        if self.clock == "vehicle":
            self.t0 = [ln.clock_s for ln in self.links]
            for ln in self.links:  # a restart before the run is not one during it
                ln.clock_went_back = None
            p, v, R_body, air, age = self._measure(now, 0.0)
        else:
            p, v, R_body, air, age = self._measure(now)
        speed = np.linalg.norm(v, axis=-1)
        slow = np.flatnonzero(speed < 1.0)
        if len(slow):
            raise SimulationFault(f"vehicle {self.links[slow[0]].agent} is not flying (ground speed {speed[slow[0]]:.1f} m/s)",
                                  self.links[slow[0]].agent)
        x = v / speed[:, None]
        y0 = R_body[:, :, 1]
        y = y0 - np.sum(y0 * x, axis=-1, keepdims=True) * x
        bad = np.linalg.norm(y, axis=-1) < 1e-6
        y[bad] = np.cross(np.array([0.0, 0.0, 1.0]), x[bad])
        y /= np.linalg.norm(y, axis=-1, keepdims=True)
        self.R_path = np.stack([x, y, np.cross(x, y)], axis=-1)
        # the anchor: root position and course onto the scenario's initial root configuration
        r = scn.dag.root
        psi_ref = float(R_to_euler(g0[r, :3, :3])[2])
        chi = math.atan2(v[r, 1], v[r, 0])
        dpsi = psi_ref - chi
        self.A = euler_to_R(0.0, 0.0, dpsi)
        self.d = g0[r, :3, 3] - self.A @ p[r]
        self.streamer.anchor = {"rotation_deg": round(math.degrees(dpsi), 4), "offset_ned_m": [round(float(c), 4) for c in self.d],
                                "root_start_ned_m": [round(float(c), 4) for c in p[r]]}
        self.streamer.lost = None
        self._last = (p, v, R_body, air, age)
        self.streamer.wall0 = time.monotonic()  # t = 0 is now
        log.info("MAVLink backend: %d vehicles, anchor rotation %.1f deg, offset %s m", self.n, math.degrees(dpsi),
                 np.round(self.d, 1).tolist())
        return self._state()

    def step(self, commands) -> BackendState:
        """Send the step's setpoints, advance the clock one ``dt`` and read the vehicles' telemetry.

        Parameters
        ----------
        commands : array, shape (N, 6)
            Commanded rates of the flight-path frame (rad/s) and speed (m/s, column 3) per agent.

        Returns
        -------
        BackendState
            The vehicles' latest configurations (NED, m) and extra columns.

        Raises
        ------
        SimulationFault
            When a vehicle's telemetry is lost for longer than the timeout.
        """
        commands = np.asarray(commands, dtype=float)
        t = self.k * self.dt
        p, v, R_body, air, _ = self._last
        eul = R_to_euler(R_body)
        alpha = eul[:, 1] + np.arcsin(np.clip(self.R_path[:, 2, 0], -1, 1))
        self.streamer.step(t, commands, self.R_path, air, -self.R_path[:, 2, 0], alpha, eul[:, 2])
        self.k += 1
        if self.clock == "vehicle":
            self._wait_clocks(self.k * self.dt)
            p, v, R_body, air, age = self._measure(time.monotonic(), self.k * self.dt)
        else:
            self.streamer.pace(self.k * self.dt)
            self.streamer.poll()
            now = time.monotonic()
            self._check_lost(now)
            p, v, R_body, air, age = self._measure(now)
        speed = np.linalg.norm(v, axis=-1)
        x_new = np.where((speed > 1.0)[:, None], v / np.maximum(speed, 1e-9)[:, None], self.R_path[..., 0])
        self.R_path = carry_path_frame(np.array(self.R_path, dtype=float), x_new, commands[:, 0] * self.dt)
        self._last = (p, v, R_body, air, age)
        return self._state()

    def _state(self) -> BackendState:
        p, _, R_body, air, age = self._last
        A = self.A
        g = se3_from_rp(A @ self.R_path, p @ A.T + self.d)
        eul = R_to_euler(A @ R_body)
        extras = dict(zip(EXTRA_COLUMNS, (eul[:, 0], eul[:, 1], eul[:, 2], air, age, np.full(len(air), self.lag))))
        return BackendState(g, None, extras)

    def close(self) -> None:
        """Close the links; stop the SITL instances we started."""
        if self.fleet is not None:
            self.fleet.stop()
        self.streamer.close()
