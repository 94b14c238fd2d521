"""``fwformation vehicle``: one JSBSim aircraft served as a MAVLink vehicle, in real time.

A stand-in for a PX4 or ArduPilot SITL: the same airframe and inner loop as
the 6-DOF backend (the scenario's ``backend.inner_loop`` with ``--scenario``,
else the default, ``energy``: :mod:`fwformation.backends.jsbsim.energy`), stepped at
``--fdm-hz`` on the wall clock, on one link (``--url``) with one system id
(``--sysid``, component 1). With it the whole loop -- ``fwformation run
--backend mavlink`` <-> UDP <-> N vehicle processes -- runs on one machine.

Emits (simulation time of the vehicle in ``time_boot_ms``):
HEARTBEAT 1 Hz (MAV_TYPE_FIXED_WING, MAV_AUTOPILOT_GENERIC, armed, the
custom mode last set by DO_SET_MODE), ATTITUDE_QUATERNION 50 Hz (body
attitude and rates), LOCAL_POSITION_NED 25 Hz (the shared NED frame about
``--origin``, by default the 6-DOF backend's), GLOBAL_POSITION_INT 10 Hz,
VFR_HUD 10 Hz.

Accepts SET_ATTITUDE_TARGET read as the emulated autopilot reads it
(``--autopilot``, :mod:`fwformation.io.autopilot_emulation`):

* ``px4`` (the default): only in OFFBOARD (custom main mode 6, the start mode
  unless ``--mode``). Attitude form (0x07): roll and pitch targets (clamped to
  50 and +-30 deg), the yaw ignored, ``thrust`` the throttle. Rates form
  (0x80): the body rates, flown on the body-rate inner loop
  (:mod:`fwformation.autopilot` ``rate``), ``thrust`` the throttle. A stream
  older than 1 s (COM_OF_LOSS_T) is lost: the vehicle holds until it resumes.
* ``ardupilot``: only in GUIDED (custom mode 15, the start mode unless
  ``--mode``). The type_mask read as ArduPlane reads it: with the attitude bit
  clear roll, pitch **and yaw** come from ``q``, with it set the rate-ignore
  bits choose; roll within +-65 deg, pitch within -20..25 deg; the yaw is a
  commanded rudder (centidegrees of the +-4500 servo range, overriding the
  inner loop's rudder); ``thrust`` is the throttle unless the throttle bit is
  set (0x47), when the own speed loop holds the last accepted
  MAV_CMD_DO_CHANGE_SPEED (178) / GUIDED_CHANGE_SPEED (43000, GUIDED only)
  airspeed (refused outside 10..30 m/s, as AIRSPEED_MIN..MAX); each of them is
  dropped 3 s after the message that set it.

Attitude targets are flown on that flight-path-frame inner loop (``energy``
or ``path``): the bank becomes the coordinated turn rate ``g tan(phi) / V``, the pitch a flight-path-angle
target (the pitch less the present body pitch minus flight-path angle, which
is the path a pitch-holding autopilot flies) tracked at 1/s. Also emitted for
``ardupilot``: NAV_CONTROLLER_OUTPUT (the roll and pitch targets flown, deg)
and SERVO_OUTPUT_RAW (servo4 = the rudder, 1500 +- 400 us: SERVO4_MIN/MAX 1100/1900), as ArduPlane
does, for comparing the two on one stream.

COMMAND_LONG DO_SET_MODE (176) and COMPONENT_ARM_DISARM (400) are
acknowledged (the mode is reported back in the heartbeat).

``--signing-key FILE``: only messages signed with that 32-byte key are
accepted (pymavlink drops the rest, counted and reported at the end); what
the vehicle sends is signed with it.

With ``--scenario`` it flies in the scenario's atmosphere (``environment``,
:mod:`fwformation.backends.atmosphere`), built from the scenario and its seed exactly as
the 6-DOF backend builds it: every vehicle process of one scenario synthesises
the same coherent turbulence field and samples it at its own position every FDM
step (its clock starts at its own start, so vehicles started a second apart
see the field advected a second apart); ``turbulence_field: jsbsim`` gives it
JSBSim's own turbulence, seeded from the scenario's seed and the agent's index.

Without fresh setpoints it **holds**: wings level, level flight, the last
commanded (else the trim) speed on its own throttle loop. A fault (ground,
stall, NaN) ends the process with exit 3 and its heartbeat stops. SIGTERM
and SIGINT end it cleanly, with the exit code of every command stopped by
them (143, 130); ``--duration`` ends it with 0. Bad flags exit 2 (one line).
"""

from __future__ import annotations

import logging
import math
import signal
import sys
import time

from fwformation.constants import FT_M, GRAVITY_MPS2
from fwformation.errors import SimulationFault
from fwformation.backends.jsbsim.layout import ALPHA as _ALPHA
from fwformation.backends.jsbsim.layout import BETA as _BETA
from fwformation.backends.jsbsim.layout import GEAR as _GEAR
from fwformation.backends.jsbsim.layout import LAT as _LAT
from fwformation.backends.jsbsim.layout import LON as _LON
from fwformation.backends.jsbsim.layout import NZ as _NZ
from fwformation.backends.jsbsim.layout import PHI as _PHI
from fwformation.backends.jsbsim.layout import PSI as _PSI
from fwformation.backends.jsbsim.layout import READ as _READ
from fwformation.backends.jsbsim.layout import VN as _VN
from fwformation.backends.jsbsim.layout import VT as _VT
from fwformation.backends.jsbsim.layout import WRITE as _WRITE
from fwformation.backends.jsbsim.layout import H as _H
from fwformation.backends.jsbsim.layout import P as _P

_AGL = _H  # the ground is at sea level (fwformation.backends.jsbsim.layout)

log = logging.getLogger(__name__)

__all__ = ["add_parser", "cmd_vehicle", "MavlinkVehicle"]

from fwformation.errors import EXIT_FAULT, EXIT_INPUT, EXIT_OK  # noqa: E402 - the table every command shares
RATES_HZ = {"ATTITUDE_QUATERNION": 50.0, "LOCAL_POSITION_NED": 25.0, "GLOBAL_POSITION_INT": 10.0, "VFR_HUD": 10.0, "HEARTBEAT": 1.0,
            "NAV_CONTROLLER_OUTPUT": 10.0, "SERVO_OUTPUT_RAW": 10.0}
ARDUPILOT_ONLY = ("NAV_CONTROLLER_OUTPUT", "SERVO_OUTPUT_RAW")
GAMMA_K = 2.0  # 1/s, flight-path angle tracking in the ardupilot profile and hold
MAX_GAMMA_RAD = math.radians(15.0)


def add_parser(sub) -> None:
    """Add the ``vehicle`` sub-command and its options to the CLI's sub-parsers ``sub`` (an ``argparse`` sub-parsers action)."""
    v = sub.add_parser(
        "vehicle",
        help="serve one JSBSim aircraft as a MAVLink vehicle on a link (a stand-in for a SITL autopilot)",
        description="One JSBSim aircraft behind the 6-DOF backend's inner loop (energy by default), in real time, on one MAVLink link: accepts the px4 "
        "profile's SET_ATTITUDE_TARGET (rates + thrust) and the ardupilot profile's attitude + DO_CHANGE_SPEED, emits "
        "HEARTBEAT, ATTITUDE_QUATERNION, LOCAL_POSITION_NED, GLOBAL_POSITION_INT, VFR_HUD. Ends on SIGTERM/SIGINT.",
    )
    v.add_argument("--url", required=True, help="the link, e.g. udpin:127.0.0.1:14600 (listen) or udpout:127.0.0.1:14540 (like PX4 SITL)")
    v.add_argument("--sysid", type=int, default=1, metavar="N", help="system id (default 1); component id 1")
    v.add_argument("--aircraft", default=None, help="airframe (default aerosonde, or the scenario's for --scenario)")
    v.add_argument("--position", metavar="N,E,D", help="start position in the shared NED frame, m (default 0,0,-100)")
    v.add_argument("--heading", type=float, metavar="DEG", help="start heading (default 0)")
    v.add_argument("--airspeed", type=float, metavar="MPS", help="start (trim) airspeed (default 22)")
    v.add_argument("--scenario", help="start at this scenario's initial configuration of --agent (position, heading, slot speed)")
    v.add_argument("--agent", help="the agent id for --scenario")
    v.add_argument("--origin", metavar="LAT,LON,ALT", help="the NED origin (default the 6-DOF backend's: 47.397742,8.545594,0)")
    v.add_argument("--fdm-hz", type=float, default=100.0, metavar="HZ", help="FDM and inner-loop rate (default 100)")
    v.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: run until SIGTERM/SIGINT)")
    v.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4",
                   help="read SET_ATTITUDE_TARGET as this autopilot does (default px4; see fwformation/io/autopilot_emulation.py)")
    v.add_argument("--mode", type=int, metavar="N", help="start custom mode (default: the one that takes setpoints: "
                   "ardupilot 15 GUIDED, px4 main mode 6 OFFBOARD); setpoints in any other mode are ignored")
    v.add_argument("--signing-key", metavar="FILE", help="accept only MAVLink 2 messages signed with this 32-byte key; sign ours")


def max_mode(autopilot: str) -> int:
    """The largest custom mode number: PX4's main mode is a byte (the HEARTBEAT's ``custom_mode`` holds it
    in bits 16-23), ArduPilot's mode number is the whole 32-bit ``custom_mode``."""
    return 255 if autopilot == "px4" else 2**32 - 1


class _Stop(Exception):
    pass


def _floats(text: str, n: int, flag: str):
    try:
        vals = [float(x) for x in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) != n or not all(math.isfinite(x) for x in vals):
        raise ValueError(f"{flag}: expected {n} comma-separated numbers, got {text!r}")
    return vals


class MavlinkVehicle:
    """One aircraft, its inner loop and its link (see the module docstring)."""

    def __init__(self, conn, sysid, airframe, position_ned, heading_rad, airspeed_mps, origin, fdm_hz=100.0,
                 atmosphere=None, jsbsim_turbulence=None, autopilot: str = "px4", mode: int | None = None,
                 inner_loop: str | None = None):
        import numpy as np

        from fwformation.backends.jsbsim.airframe import load_fdm, trim_level
        from fwformation.backends.jsbsim.autopilot import PATH_FRAME_LOOPS, make_autopilot
        from fwformation.backends.jsbsim.layout import WIND_WRITE
        from fwformation.config.scenario import BackendSpec
        from fwformation.geometry.frames import ecef_to_ned_rotation, geodetic_to_ecef, ned_to_geodetic
        from fwformation.io.autopilot_emulation import ARDUPLANE_GUIDED, PX4_OFFBOARD, ArduPlaneGuided, Px4Offboard

        self.np = np
        self.conn = conn
        self.sysid = sysid
        self.af = airframe
        self.h = 1.0 / fdm_hz
        self.lat0, self.lon0, self.alt0 = math.radians(origin[0]), math.radians(origin[1]), float(origin[2])
        lat, lon, h_sl = ned_to_geodetic(np.asarray(position_ned, dtype=float), self.lat0, self.lon0, self.alt0)
        self.fdm = fdm = load_fdm(airframe, self.h)
        # the scenario's atmosphere (fwformation.backends.atmosphere), as the 6-DOF backend flies it: trimmed in the
        # wind where it starts (``airspeed_mps`` is then the speed over ground along the heading, as there)
        self.atm = atmosphere
        air_heading, airspeed = math.degrees(heading_rad) % 360.0, airspeed_mps
        wind = None if atmosphere is None else atmosphere.start_wind(np.asarray(position_ned, dtype=float))
        if wind is not None and np.any(wind != 0.0):
            air = airspeed_mps * np.array([math.cos(heading_rad), math.sin(heading_rad), 0.0]) - wind
            air[2] = 0.0  # level in the air; a vertical wind carries it up or down (trim_level)
            airspeed = float(np.linalg.norm(air))
            air_heading = math.degrees(math.atan2(air[1], air[0])) % 360.0
        tp = trim_level(fdm, airspeed, float(h_sl), air_heading, math.degrees(lat), math.degrees(lon), wind_ned_mps=wind)
        for prop, val in (jsbsim_turbulence or {}).items():
            fdm[prop] = val
        pm = fdm.get_property_manager()
        self.nr = [pm.get_node(p, False) for p in _READ]
        self.nw = [pm.get_node(p, False) for p in _WRITE]
        self.n_wind = [pm.get_node(p, False) for p in WIND_WRITE]
        self.n_read = len(_READ)
        trims = {"roll": [tp["roll_trim_norm"]], "pitch": [tp["pitch_trim_norm"]], "yaw": [tp["yaw_trim_norm"]],
                 "throttle": [tp["throttle"]]}
        # the attitude targets are flown on a flight-path-frame loop: the scenario's (a body-rate "rate" one: the default)
        self.inner_loop = inner_loop if inner_loop in PATH_FRAME_LOOPS else BackendSpec().inner_loop
        self.ap = make_autopilot(self.inner_loop, [airframe.gains], [airframe.limits], {**trims, "airspeed": [airspeed]},
                                 self.h, [airframe.data])
        self.max_bank_rad = float(airframe.limits["max_bank_rad"])
        self.ap_rate = make_autopilot("rate", [airframe.gains], [airframe.limits], trims, self.h)
        self.autopilot = autopilot
        if autopilot == "ardupilot":
            self.emu = ArduPlaneGuided(mode=ARDUPLANE_GUIDED if mode is None else mode, speed=float(airspeed_mps))
        else:
            self.emu = Px4Offboard(mode=PX4_OFFBOARD if mode is None else mode)
        self.flown = None  # the Targets of the last step
        self.alpha_stall = airframe.limits["alpha_stall_rad"]
        self.trim_alpha = math.radians(tp["alpha_deg"])
        self.raw = np.zeros(self.n_read)
        self._read()
        v = self.v_ned()
        self.v_prev = v.copy()
        self.a_est = np.zeros(3)
        x = v / np.linalg.norm(v)
        zb = self.R_body()[:, 1]
        y = zb - x * float(x @ zb)
        y /= np.linalg.norm(y)
        self.R_path = np.stack([x, y, np.cross(x, y)], axis=-1)
        self.v_cmd = float(airspeed_mps)
        self.t = 0.0
        self.surf = np.array([0.0, 0.0, 0.0, tp["throttle"]])
        self.atm_on = atmosphere is not None and atmosphere.varies
        if self.atm_on:
            self._atm = atmosphere.packed()
            atmosphere.set_origin(self._atm[0], self.lat0, self.lon0)
            self._origin_ecef = geodetic_to_ecef(self.lat0, self.lon0, self.alt0)
            self._ecef_to_ned = ecef_to_ned_rotation(self.lat0, self.lon0)
            self.wind_fps = np.zeros((1, 3))
            self._update_wind()
        self.next_emit = {k: 0.0 for k in RATES_HZ if autopilot == "ardupilot" or k not in ARDUPILOT_ONLY}
        self.counts = {"SET_ATTITUDE_TARGET": 0, "COMMAND_LONG": 0, "ignored": 0}

    @property
    def custom_mode(self) -> int:
        """The HEARTBEAT custom_mode: ArduPlane's mode number, or PX4's main mode << 16."""
        return self.emu.mode if self.autopilot == "ardupilot" else (self.emu.mode << 16)

    # ------------------------------------------------------------ state
    def _update_wind(self):
        """The atmosphere's wind at the aircraft now, written for the next FDM step (as the backend does)."""
        from fwformation.backends.atmosphere import wind_update
        from fwformation.backends.jsbsim.layout import H, LAT, LON

        par, lo, hi = self._atm
        wind_update(par, lo, hi, self.raw[None, :], LAT, LON, H, self._origin_ecef, self._ecef_to_ned, self.t,
                    self.wind_fps)
        for nd, val in zip(self.n_wind, self.wind_fps[0]):
            nd.set_double_value(float(val))

    def _read(self):
        for c, nd in enumerate(self.nr):
            self.raw[c] = nd.get_double_value()

    def v_ned(self):
        """The aircraft's velocity in NED, m/s, shape (3,)."""
        from fwformation.backends.jsbsim.airframe import FT

        return self.raw[_VN:_VN + 3] * FT

    def R_body(self):
        """The body (FRD) -> NED rotation of the aircraft's Euler angles, shape (3, 3)."""
        from fwformation.geometry.frames import euler_to_R

        return euler_to_R(self.raw[_PHI], self.raw[_PHI + 1], self.raw[_PHI + 2])

    def position(self):
        """The aircraft's position in NED about the vehicle's origin, m, shape (3,)."""
        from fwformation.backends.jsbsim.airframe import FT
        from fwformation.geometry.frames import ecef_to_ned, geodetic_to_ecef

        return ecef_to_ned(geodetic_to_ecef(self.raw[_LAT], self.raw[_LON], self.raw[_H] * FT), self.lat0, self.lon0, self.alt0)

    # ------------------------------------------------------------ link
    def handle(self, msg, now_t):
        """Act on one received message at vehicle time ``now_t`` (s).

        SET_ATTITUDE_TARGET goes to the profile's emulation (counted, or counted as ignored);
        COMMAND_LONG/INT (DO_CHANGE_SPEED, DO_SET_MODE, ARM_DISARM) is acted on and acknowledged, any
        other command answered MAV_RESULT_UNSUPPORTED. Messages for another system id are dropped.
        """
        mtype = msg.get_type()
        if mtype == "SET_ATTITUDE_TARGET":
            if msg.target_system not in (0, self.sysid):
                return
            self.counts[mtype] += 1
            if not self.emu.set_attitude_target(msg, now_t):
                self.counts["ignored"] += 1
        elif mtype in ("COMMAND_LONG", "COMMAND_INT"):
            if msg.target_system not in (0, self.sysid):
                return
            self.counts["COMMAND_LONG"] += 1
            result = 0  # MAV_RESULT_ACCEPTED
            params = (msg.param1, msg.param2, msg.param3, msg.param4)
            if msg.command in (178, 43000):
                result = self.emu.command(msg.command, params, now_t)
            elif msg.command == 176:
                mode = msg.param2  # a float from the link: a hostile or broken peer sends NaN, 1e12, 2.5
                if math.isfinite(mode) and mode == int(mode) and 0 <= mode <= max_mode(self.autopilot):
                    self.emu.set_mode(int(mode))
                else:
                    result = 2  # MAV_RESULT_DENIED: not a mode this autopilot has
            elif msg.command == 400:
                pass  # always armed: it is flying
            else:
                result = 3  # MAV_RESULT_UNSUPPORTED
            self.conn.mav.command_ack_send(msg.command, result)

    def poll(self, limit: int = 50):
        """Drain the link (non-blocking) and :meth:`handle` every message, at most ``limit`` a step (a flood must not
        stop the FDM and the telemetry: the rest waits for the next step); a refused port or a corrupt packet ends
        the drain."""
        for _ in range(limit):
            try:
                msg = self.conn.recv_match(blocking=False)
            except (OSError, ValueError):
                break
            if msg is None:
                break
            if msg.get_type() != "BAD_DATA":
                self.handle(msg, self.t)

    def emit(self):
        """Send the telemetry of this step: HEARTBEAT (1 Hz), ATTITUDE_QUATERNION, LOCAL_POSITION_NED (m, m/s), GLOBAL_POSITION_INT (deg 1e7, mm) and VFR_HUD, at the vehicle's telemetry rates, stamped with its clock."""
        np = self.np
        from fwformation.backends.jsbsim.airframe import FT
        from fwformation.io.mavlink import euler_to_quat, time_boot_ms

        mav = self.conn.mav
        t = self.t
        ms = time_boot_ms(t)
        r = self.raw
        for name in list(self.next_emit):
            hz = RATES_HZ[name]
            if t + 1e-9 < self.next_emit[name]:
                continue
            self.next_emit[name] += 1.0 / hz
            if self.next_emit[name] <= t:
                self.next_emit[name] = t + 1.0 / hz
            if name == "HEARTBEAT":
                ap = 3 if self.autopilot == "ardupilot" else 12  # MAV_AUTOPILOT_ARDUPILOTMEGA / PX4
                mav.heartbeat_send(1, ap, 1 | 128 | 8, self.custom_mode, 4)  # FIXED_WING, custom|armed|guided, ACTIVE
            elif name == "NAV_CONTROLLER_OUTPUT":
                f = self.flown
                nav_roll = math.degrees(f.roll) if f is not None and f.roll is not None else 0.0
                nav_pitch = math.degrees(f.pitch) if f is not None and f.pitch is not None else 0.0
                mav.nav_controller_output_send(nav_roll, nav_pitch, int(round(math.degrees(r[_PSI]))) % 360, 0, 0, 0.0, 0.0, 0.0)
            elif name == "SERVO_OUTPUT_RAW":
                f = self.flown
                rud = f.rudder if f is not None and f.rudder is not None else 0.0
                mav.servo_output_raw_send(int(t * 1e6) % (1 << 32), 0, 1500, 1500, 1000 + int(round(1000 * self.surf[3])),
                                          int(round(1500 + 400 * rud)), 0, 0, 0, 0)
            elif name == "ATTITUDE_QUATERNION":
                q = euler_to_quat(r[_PHI], r[_PHI + 1], r[_PHI + 2])
                mav.attitude_quaternion_send(ms, q[0], q[1], q[2], q[3], r[_P], r[_P + 1], r[_P + 2])
            elif name == "LOCAL_POSITION_NED":
                p = self.position()
                v = self.v_ned()
                mav.local_position_ned_send(ms, p[0], p[1], p[2], v[0], v[1], v[2])
            elif name == "GLOBAL_POSITION_INT":
                v = self.v_ned()
                h = r[_H] * FT
                hdg = int(round(math.degrees(r[_PSI]) % 360.0 * 100)) % 36000
                mav.global_position_int_send(ms, int(round(math.degrees(r[_LAT]) * 1e7)), int(round(math.degrees(r[_LON]) * 1e7)),
                                             int(round(h * 1000)), int(round(r[_AGL] * FT * 1000)),
                                             int(round(v[0] * 100)), int(round(v[1] * 100)), int(round(v[2] * 100)), hdg)
            elif name == "VFR_HUD":
                v = self.v_ned()
                mav.vfr_hud_send(float(r[_VT] * FT), float(np.hypot(v[0], v[1])), int(round(math.degrees(r[_PSI]) % 360.0)) % 360,
                                 int(round(100 * self.surf[3])), float(r[_H] * FT), float(-v[2]))

    # ------------------------------------------------------------ one FDM step
    def _commands(self):
        """(omega of the path frame or body rates, speed command, throttle override or None, rudder override or None, kind)."""
        np = self.np
        tg = self.emu.targets(self.t, float(self.raw[_VT]) * 0.3048)
        self.flown = tg
        if tg.speed is not None:
            self.v_cmd = tg.speed
        if tg.rates is not None:  # PX4 0x80: body rates on the rate loop
            return np.asarray(tg.rates, dtype=float), self.v_cmd, tg.throttle, None, "rate"
        v = self.v_ned()
        V = max(float(np.linalg.norm(v)), 1.0)
        gamma = math.asin(max(-1.0, min(1.0, -v[2] / V)))
        bank = 0.0 if tg.roll is None else tg.roll  # no target: wings level, level flight
        # an autopilot holding pitch theta flies the path theta - (theta - gamma) of its present angle of attack
        gamma_t = 0.0 if tg.pitch is None else tg.pitch - (float(self.raw[_PHI + 1]) - gamma)
        bank = max(-self.max_bank_rad, min(self.max_bank_rad, bank))
        gamma_t = max(-MAX_GAMMA_RAD, min(MAX_GAMMA_RAD, gamma_t))
        psi_dot = GRAVITY_MPS2 * math.tan(bank) / V
        gamma_dot = GAMMA_K * (gamma_t - gamma)
        chi = math.atan2(v[1], v[0])
        y_h = np.array([-math.sin(chi), math.cos(chi), 0.0])
        w_world = psi_dot * np.array([0.0, 0.0, 1.0]) + gamma_dot * y_h
        return self.R_path.T @ w_world, self.v_cmd, tg.throttle, tg.rudder, "path"

    def step(self):
        """One control step of the aircraft: the inner loop (``path``, or ``rate`` for a body-rate setpoint) onto the latest setpoint, then the FDM steps of one control period; advances the vehicle's clock."""
        np = self.np
        from fwformation.backends.jsbsim.autopilot import Measurement
        from fwformation.backends.jsbsim.backend import carry_path_frame

        h = self.h
        r = self.raw
        omega, v_cmd, thrust, rudder, kind = self._commands()
        R_body = self.R_body()
        meas = Measurement(v_ned=self.v_ned()[None], a_ned=self.a_est[None], R_body=R_body[None], pqr=r[None, _P:_P + 3],
                           airspeed=np.array([r[_VT] * FT_M]), alpha=np.array([r[_ALPHA]]), beta=np.array([r[_BETA]]),
                           nz=np.array([r[_NZ]]), altitude_m=np.array([r[_H] * FT_M]))
        loop = self.ap_rate if kind == "rate" else self.ap
        sc, _ = loop.update(meas, (R_body if kind == "rate" else self.R_path)[None], np.asarray(omega, dtype=float)[None],
                            np.array([v_cmd]))
        # ArduPlane's yaw-as-rudder: + is nose right there; this airframe's + rudder is nose left
        rud = sc.rudder[0] if rudder is None else -rudder
        self.surf[:] = (sc.aileron[0], sc.elevator[0], rud, sc.throttle[0] if thrust is None else thrust)
        for nd, val in zip(self.nw, self.surf):
            nd.set_double_value(float(val))
        self.fdm.run()
        self._read()
        self.t += h
        if self.atm_on:
            self._update_wind()
        v = self.v_ned()
        self.a_est += (h / (0.05 + h)) * ((v - self.v_prev) / h - self.a_est)
        x_new = v / max(float(np.linalg.norm(v)), 1e-9)
        roll = float(omega[0]) * h if kind == "path" else 0.0
        self.R_path = carry_path_frame(np.array(self.R_path[None], dtype=float), x_new[None], [roll])[0]
        self.v_prev = v
        self._check()

    def _check(self):
        r = self.raw
        if not self.np.all(self.np.isfinite(r)):
            raise SimulationFault("the JSBSim state is not finite (NaN)")
        if r[_AGL] * FT_M <= 0.0 or r[_GEAR] != 0.0:
            raise SimulationFault(f"hit the ground (altitude above ground {r[_AGL] * FT_M:.1f} m)")
        if r[_ALPHA] > self.alpha_stall:
            raise SimulationFault(f"stalled: alpha = {math.degrees(r[_ALPHA]):.1f} deg")


def _start_point(args):
    """(airframe name, position NED, heading rad, airspeed) from --scenario/--agent or the explicit flags."""
    if args.scenario:
        import numpy as np

        from fwformation.formation.ideal import ideal_formation, initial_configurations
        from fwformation.geometry.frames import R_to_euler
        from fwformation.config.scenario import ScenarioError, load_scenario, resolve_scenario_path

        if not args.agent:
            raise ValueError("--scenario: needs --agent ID")
        try:
            scn = load_scenario(resolve_scenario_path(args.scenario))
        except ScenarioError as exc:
            raise ValueError(str(exc)) from None
        ids = [a.id for a in scn.agents]
        if args.agent not in ids:
            raise ValueError(f"--agent: {args.agent!r} is not an agent of {scn.name} ({', '.join(ids)})")
        k = ids.index(args.agent)
        g0 = initial_configurations(scn)
        _, xi, _, _ = ideal_formation(scn, scn.reference.twist(0.0))
        name = args.aircraft or scn.agents[k].aircraft or scn.backend.aircraft
        return name, np.array(g0[k, :3, 3]), float(R_to_euler(g0[k, :3, :3])[2]), float(xi[k, 3]), (scn, k)
    pos = _floats(args.position, 3, "--position") if args.position else [0.0, 0.0, -100.0]
    if not all(abs(x) <= 1e7 for x in pos):
        raise ValueError(f"--position: each coordinate must be within 1e7 m, got {args.position!r}")
    if args.heading is not None and not (math.isfinite(args.heading) and abs(args.heading) <= 360.0):
        raise ValueError(f"--heading: must be a number of degrees from -360 to 360, got {args.heading:g}")
    heading = math.radians(args.heading or 0.0)
    speed = 22.0 if args.airspeed is None else args.airspeed
    if not (speed > 0 and math.isfinite(speed)):
        raise ValueError(f"--airspeed: must be positive, got {speed:g}")
    return args.aircraft or "aerosonde", pos, heading, speed, None


def cmd_vehicle(args) -> int:
    """``fwformation vehicle``: serve one JSBSim aircraft on a MAVLink link until SIGTERM/SIGINT or ``--duration``; returns the exit code (0 ok, 2 invalid input, 3 the aircraft faulted, 130/143 on a signal)."""
    from fwformation.backends.jsbsim.airframe import AirframeError, find_airframe
    from fwformation.constants import ORIGIN_ALT_M, ORIGIN_LAT_DEG, ORIGIN_LON_DEG
    from fwformation.io.mavlink import MavlinkError, open_link, parse_url

    from fwformation.config.userdata import printable

    def fail(msg):
        print(f"error: {printable(msg)}", file=sys.stderr)
        return EXIT_INPUT

    try:
        url = parse_url(args.url)
    except MavlinkError as exc:
        return fail(f"--url: {exc}")
    if not 1 <= args.sysid <= 255:
        return fail(f"--sysid: {args.sysid} is outside 1..255")
    if args.mode is not None and not 0 <= args.mode <= max_mode(args.autopilot):
        return fail(f"--mode: {args.mode} is outside 0..{max_mode(args.autopilot)} ({args.autopilot}'s custom modes)")
    if not (args.fdm_hz >= 20 and math.isfinite(args.fdm_hz)):
        return fail(f"--fdm-hz: must be at least 20, got {args.fdm_hz:g}")
    if not args.fdm_hz <= 10000:
        return fail(f"--fdm-hz: must be at most 10000, got {args.fdm_hz:g}")
    if args.duration is not None and not (args.duration > 0 and math.isfinite(args.duration)):
        return fail(f"--duration: must be a positive number of seconds, got {args.duration:g}")
    try:
        if args.origin:
            from fwformation.io.acmi import parse_origin

            try:
                origin = parse_origin(args.origin)
            except ValueError as exc:
                raise ValueError(f"--origin: {exc}") from None
        else:
            origin = (ORIGIN_LAT_DEG, ORIGIN_LON_DEG, ORIGIN_ALT_M)
        if args.aircraft is not None:
            from fwformation.config.userdata import check_id

            problem = check_id(args.aircraft, "an airframe name")
            if problem:
                raise ValueError(f"--aircraft: {problem}")
        name, pos, heading, speed, scn_k = _start_point(args)
        af = find_airframe(name)
        lo, hi = af.envelope_mps
        if not lo <= speed <= hi:
            raise ValueError(f"--airspeed: {speed:g} m/s is outside {name}'s envelope {lo:g}..{hi:g} m/s")
    except (ValueError, AirframeError) as exc:
        return fail(str(exc))
    atm = turb = None
    if scn_k is not None:  # the scenario's environment: the same atmosphere as every other vehicle of the run
        from fwformation.backends.atmosphere import build_atmosphere, jsbsim_turbulence_settings

        scn, k = scn_k
        atm = build_atmosphere(scn)
        if scn.environment.turbulence_field == "jsbsim":
            turb = jsbsim_turbulence_settings(scn.environment, scn.seed, k)
    if pos[2] > -10.0:
        return fail(f"--position: the aircraft would start {-pos[2]:.0f} m above the ground; start it at least 10 m up (D <= -10)")
    key = None
    if args.signing_key is not None:
        from fwformation.io.mavlink_signing import load_key

        try:
            key = load_key(args.signing_key)
        except MavlinkError as exc:
            return fail(f"--signing-key: {exc}")
    try:
        conn = open_link(url, args.sysid, component=1)
    except MavlinkError as exc:
        return fail(str(exc))
    if key is not None:
        from fwformation.io.mavlink_signing import sign_link

        sign_link(conn, key, 0, accept_unsigned=False)
    try:
        veh = MavlinkVehicle(conn, args.sysid, af, pos, heading, speed, origin, args.fdm_hz, atm, turb,
                             autopilot=args.autopilot, mode=args.mode,
                             **({"inner_loop": scn_k[0].backend.inner_loop} if scn_k is not None else {}))
    except AirframeError as exc:  # the model does not load
        conn.close()
        return fail(str(exc))
    except Exception as exc:  # a trim failure
        conn.close()
        print(f"fault: vehicle {args.sysid}: could not start {name} at {speed:.1f} m/s: {printable(exc)}", file=sys.stderr)
        return EXIT_FAULT

    stop = {"sig": None}

    def on_signal(signum, _frame):
        stop["sig"] = signum

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    print(f"vehicle {args.sysid}: {name} on {url} as {args.autopilot} (mode {veh.custom_mode}{', signed' if key else ''}), "
          f"at N {pos[0]:.1f} E {pos[1]:.1f} D {pos[2]:.1f} m, heading {math.degrees(heading):.0f} deg, {speed:.1f} m/s",
          file=sys.stderr, flush=True)
    code = EXIT_OK
    h = veh.h
    wall0 = time.monotonic()
    k = 0
    try:
        while stop["sig"] is None:
            if args.duration is not None and veh.t >= args.duration - 1e-9:
                break
            veh.poll()
            veh.emit()
            veh.step()
            k += 1
            delay = wall0 + k * h - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.25:
                log.warning("vehicle %d: %.2f s behind the wall clock; resynchronising", args.sysid, -delay)
                wall0 = time.monotonic() - k * h
    except SimulationFault as exc:
        print(f"fault: vehicle {args.sysid} at t = {veh.t:.2f} s: {exc}", file=sys.stderr)
        code = EXIT_FAULT
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
        conn.close()
    sig = ""
    if key is not None:
        sg = conn.mav.signing
        sig = f", {sg.goodsig_count} signed messages accepted, {sg.reject_count} unsigned or wrongly signed rejected"
    how = f" by {signal.Signals(stop['sig']).name}" if stop["sig"] is not None else ""
    print(f"vehicle {args.sysid}: stopped{how} at t = {veh.t:.2f} s ({veh.counts['SET_ATTITUDE_TARGET']} setpoints, "
          f"{veh.counts['COMMAND_LONG']} commands received, {veh.counts['ignored']} setpoints ignored outside "
          f"{'GUIDED' if args.autopilot == 'ardupilot' else 'OFFBOARD'} or not finite{sig})", file=sys.stderr)
    if code == EXIT_OK and stop["sig"] is not None:
        return 128 + int(stop["sig"])  # 130 for SIGINT, 143 for SIGTERM, as every command
    return code
