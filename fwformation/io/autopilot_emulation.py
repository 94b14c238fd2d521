"""How ArduPlane and PX4 read an offboard SET_ATTITUDE_TARGET stream, for ``fwformation vehicle``.

Pure bookkeeping, no physics: each class takes the decoded messages and
answers, at any time of the vehicle's clock, which targets the autopilot would
be flying. ``fwformation vehicle --autopilot ardupilot|px4`` flies those
targets on its JSBSim aircraft (:mod:`fwformation.cli.vehicle`); the SITL tests
compare the answers with a real ArduPlane on the same stream.

ArduPlane (``ArduPlane/GCS_Mavlink.cpp``, ``mode_guided.cpp``,
``Attitude.cpp`` of the build in ``../shared/sitl``)
    * used only in GUIDED (custom mode 15); silently ignored otherwise;
    * the type_mask is inverted; with the attitude bit clear, roll, pitch **and
      yaw** are taken from ``q``; with it set, the rate-ignore bits choose
      which of them (``(m & 0x81) or m == 0x80`` for roll, likewise pitch 0x82,
      yaw 0x84, ``m`` = the inverted mask & 0x87);
    * roll: ``nav_roll = clamp(roll, +-ROLL_LIMIT_DEG)``, less at low airspeed
      (stall prevention: the load factor ``1/sqrt(cos(roll))`` at most
      ``airspeed / AIRSPEED_MIN``); pitch:
      ``nav_pitch = clamp(pitch, PTCH_LIM_MIN_DEG, PTCH_LIM_MAX_DEG)``;
    * yaw: the rudder servo output is the yaw in centidegrees, limited to the
      +-4500 servo range (``calc_nav_yaw_coordinated``): yaw 0 is a neutral
      rudder, the present heading is a rudder hard over;
    * thrust: the throttle (percent = thrust * 100) when the throttle bit is
      clear and TRIM_THROTTLE > 1; otherwise TECS flies the throttle to the
      last DO_CHANGE_SPEED airspeed;
    * each of roll, pitch, yaw and throttle is forgotten 3000 ms (of the
      vehicle's time) after the message that set it; the aircraft then flies
      its own loiter navigation (here: wings level, level flight);
    * MAV_CMD_DO_CHANGE_SPEED (178) and, in GUIDED only,
      MAV_CMD_GUIDED_CHANGE_SPEED (43000) are accepted for an airspeed within
      AIRSPEED_MIN..MAX and refused (MAV_RESULT_FAILED) outside it.

PX4 (fixed wing, offboard)
    * used only in OFFBOARD (main mode 6);
    * attitude bit clear (e.g. 0x07): roll and pitch from ``q`` (clamped to
      FW_R_LIM, FW_P_LIM_MIN/MAX), the yaw ignored (the fixed-wing controller
      coordinates the turn), ``thrust`` the throttle;
    * attitude bit set (0x80): body rates (roll, pitch, yaw rate, FRD) and
      ``thrust``;
    * a stream older than COM_OF_LOSS_T (1 s) is lost: PX4 leaves OFFBOARD for
      its failsafe (here: wings level, level flight, the last speed) and
      re-enters it by itself when setpoints come again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Targets", "ArduPlaneGuided", "Px4Offboard", "ARDUPLANE_DEFAULTS", "PX4_DEFAULTS", "ardupilot_axes"]

MAV_RESULT_ACCEPTED, MAV_RESULT_FAILED = 0, 4
ARDUPLANE_GUIDED = 15
PX4_OFFBOARD = 6
#: the parameters of the SITL builds' defaults (plane.parm; PX4's fixed-wing defaults)
ARDUPLANE_DEFAULTS = {"ROLL_LIMIT_DEG": 65.0, "STALL_PREVENTION": 1, "PTCH_LIM_MIN_DEG": -20.0, "PTCH_LIM_MAX_DEG": 25.0, "TRIM_THROTTLE": 50.0,
                      "AIRSPEED_MIN": 10.0, "AIRSPEED_MAX": 30.0, "GUIDED_TIMEOUT_MS": 3000}
PX4_DEFAULTS = {"FW_R_LIM": 50.0, "FW_P_LIM_MIN": -30.0, "FW_P_LIM_MAX": 30.0, "COM_OF_LOSS_T": 1.0}


@dataclass
class Targets:
    """What the autopilot flies now; None where it flies its own navigation (or its own speed loop).

    Attributes
    ----------
    roll, pitch : float or None
        Attitude targets, rad.
    rates : tuple of 3 floats or None
        Body rate targets (p, q, r), rad/s, FRD (PX4's 0x80 form).
    rudder : float or None
        A commanded rudder, -1..1 of the servo range, + = nose right (ArduPlane's yaw-as-rudder).
    throttle : float or None
        0..1.
    speed : float or None
        The airspeed its own speed loop holds, m/s (ArduPlane: the last accepted speed command).
    """

    roll: float | None = None
    pitch: float | None = None
    rates: tuple | None = None
    rudder: float | None = None
    throttle: float | None = None
    speed: float | None = None


def _euler(q):
    """(roll, pitch, yaw) rad of a MAVLink quaternion (w, x, y, z), as ArduPilot's Quaternion::get_euler_* compute them."""
    w, x, y, z = (float(c) for c in q)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def finite_setpoint(msg, q_used: bool, rates_used: bool, thrust_used: bool) -> bool:
    """Whether the fields of a SET_ATTITUDE_TARGET that its type_mask uses can be flown: finite, and the quaternion
    not zero. A broken or hostile peer's NaN would otherwise pass the clamps as their upper limit (``min(hi, nan)``
    is ``hi``) or reach the FDM; such a setpoint is dropped, as if it had not come, and the vehicle holds as without
    one. Fields the mask ignores are not looked at (a sender may leave NaN there)."""
    fields = []
    if q_used:
        q = [float(c) for c in msg.q]
        if not sum(c * c for c in q) > 1e-12:
            return False
        fields += q
    if rates_used:
        fields += [float(msg.body_roll_rate), float(msg.body_pitch_rate), float(msg.body_yaw_rate)]
    if thrust_used:
        fields.append(float(msg.thrust))
    return all(math.isfinite(x) for x in fields)


def ardupilot_axes(type_mask: int) -> tuple:
    """(roll, pitch, yaw, throttle) taken from a SET_ATTITUDE_TARGET by ArduPlane, for this type_mask."""
    inv = (int(type_mask) ^ 0xFF) & 0xFF
    m = inv & 0b10000111
    roll = bool(m & 0b10000001) or m == 0b10000000
    pitch = bool(m & 0b10000010) or m == 0b10000000
    yaw = bool(m & 0b10000100) or m == 0b10000000
    return roll, pitch, yaw, bool(inv & 0b01000000)


class ArduPlaneGuided:
    """ArduPlane's handling of SET_ATTITUDE_TARGET and speed commands (see the module docstring)."""

    def __init__(self, params: dict | None = None, mode: int = ARDUPLANE_GUIDED, speed: float | None = None):
        self.p = dict(ARDUPLANE_DEFAULTS, **(params or {}))
        self.mode = int(mode)
        self.forced = {}  # axis -> (value, time of the message, s)
        self.speed = speed
        self.ignored = 0  # setpoints that came outside GUIDED, or with numbers that cannot be flown

    def set_attitude_target(self, msg, t: float) -> bool:
        """Take one decoded SET_ATTITUDE_TARGET at vehicle time t (s); False if ignored (not GUIDED, or not finite)."""
        use_r, use_p, use_y, use_t = ardupilot_axes(msg.type_mask)
        if self.mode != ARDUPLANE_GUIDED or not finite_setpoint(msg, use_r or use_p or use_y, False, use_t):
            self.ignored += 1
            return False
        roll, pitch, yaw = _euler(msg.q)
        if use_r:
            self.forced["roll"] = (roll, t)
        if use_p:
            self.forced["pitch"] = (pitch, t)
        if use_y:
            self.forced["yaw"] = (yaw, t)
        if use_t:
            self.forced["throttle"] = (float(msg.thrust), t)
        return True

    def set_mode(self, mode: int) -> None:
        """DO_SET_MODE: ArduPlane forgets the external attitude on every mode change."""
        self.mode = int(mode)
        self.forced.clear()

    def command(self, command: int, params, t: float) -> int:
        """A speed command (178 or 43000); returns the MAV_RESULT ArduPlane gives it."""
        if not all(math.isfinite(float(x)) for x in params[:2]):  # NaN or inf from the link: no speed at all
            return MAV_RESULT_FAILED
        if command == 178:
            speed_type, v = int(params[0]), float(params[1])
            if speed_type != 0:
                return MAV_RESULT_FAILED
        elif command == 43000:
            if self.mode != ARDUPLANE_GUIDED:
                return MAV_RESULT_FAILED
            v = float(params[1])
        else:
            return MAV_RESULT_FAILED
        if not (self.p["AIRSPEED_MIN"] <= v <= self.p["AIRSPEED_MAX"]):
            return MAV_RESULT_FAILED
        self.speed = v
        return MAV_RESULT_ACCEPTED

    def _fresh(self, axis: str, t: float):
        got = self.forced.get(axis)
        if got is None or (t - got[1]) * 1000.0 >= self.p["GUIDED_TIMEOUT_MS"]:
            return None
        return got[0]

    def roll_limit(self, airspeed: float | None) -> float:
        """ROLL_LIMIT_DEG, less where stall prevention limits the load factor (``update_load_factor``), rad.

        ArduPlane allows the load factor ``1/sqrt(cos(roll))`` up to ``airspeed / AIRSPEED_MIN``: the bank
        limit is ``acos((AIRSPEED_MIN / airspeed)^2)``, never below 25 deg (25 deg below AIRSPEED_MIN).
        """
        lim = math.radians(self.p["ROLL_LIMIT_DEG"])
        if airspeed is None or not self.p.get("STALL_PREVENTION", 1):
            return lim
        n_max = airspeed / max(self.p["AIRSPEED_MIN"], 1.0)
        if n_max <= 1.0:
            return min(lim, math.radians(25.0))
        return min(lim, max(math.acos(min(1.0, 1.0 / n_max**2)), math.radians(25.0)))

    def targets(self, t: float, airspeed: float | None = None) -> Targets:
        """The targets at vehicle time t (s); ``airspeed`` (m/s) for the stall-prevention bank limit."""
        out = Targets(speed=self.speed)
        if self.mode != ARDUPLANE_GUIDED:
            return out
        lim = self.roll_limit(airspeed)
        r = self._fresh("roll", t)
        if r is not None:
            out.roll = max(-lim, min(lim, r))
        p = self._fresh("pitch", t)
        if p is not None:
            out.pitch = max(math.radians(self.p["PTCH_LIM_MIN_DEG"]), min(math.radians(self.p["PTCH_LIM_MAX_DEG"]), p))
        y = self._fresh("yaw", t)
        if y is not None:
            cd = math.degrees(y) * 100.0  # centidegrees, -18000..18000, used as the rudder servo output
            out.rudder = max(-4500.0, min(4500.0, cd)) / 4500.0
        th = self._fresh("throttle", t)
        if th is not None and self.p["TRIM_THROTTLE"] > 1:
            out.throttle = max(0.0, min(1.0, th))
        return out


class Px4Offboard:
    """PX4's fixed-wing handling of offboard SET_ATTITUDE_TARGET (see the module docstring)."""

    def __init__(self, params: dict | None = None, mode: int = PX4_OFFBOARD):
        self.p = dict(PX4_DEFAULTS, **(params or {}))
        self.mode = int(mode)
        self.last = None  # (Targets, time)
        self.ignored = 0

    def set_attitude_target(self, msg, t: float) -> bool:
        """Take one SET_ATTITUDE_TARGET received at time t (s) as PX4 would; False (counted in ``ignored``) unless in OFFBOARD and finite."""
        mask = int(msg.type_mask)
        if self.mode != PX4_OFFBOARD or not finite_setpoint(msg, not mask & 0x80, bool(mask & 0x80), not mask & 0x40):
            self.ignored += 1
            return False
        thr = None if mask & 0x40 else max(0.0, min(1.0, float(msg.thrust)))
        if mask & 0x80:
            tg = Targets(rates=(float(msg.body_roll_rate), float(msg.body_pitch_rate), float(msg.body_yaw_rate)), throttle=thr)
        else:
            roll, pitch, _ = _euler(msg.q)
            rl = math.radians(self.p["FW_R_LIM"])
            tg = Targets(roll=max(-rl, min(rl, roll)),
                         pitch=max(math.radians(self.p["FW_P_LIM_MIN"]), min(math.radians(self.p["FW_P_LIM_MAX"]), pitch)),
                         throttle=thr)
        self.last = (tg, t)
        return True

    def set_mode(self, mode: int) -> None:
        """Set PX4's main mode (an int; :data:`PX4_OFFBOARD` is offboard)."""
        self.mode = int(mode)

    def command(self, command: int, params, t: float) -> int:
        """A COMMAND_LONG at time t (s): PX4 accepts no speed command in offboard attitude/rate control, so always ``MAV_RESULT_FAILED``."""
        return MAV_RESULT_FAILED  # no speed commands in offboard attitude/rate control

    def targets(self, t: float, airspeed: float | None = None) -> Targets:
        """The targets PX4 flies at time t (s): the last setpoint while in OFFBOARD and younger than ``COM_OF_LOSS_T``, else none."""
        if self.mode != PX4_OFFBOARD or self.last is None or t - self.last[1] > self.p["COM_OF_LOSS_T"]:
            return Targets()
        return self.last[0]
