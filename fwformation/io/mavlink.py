"""MAVLink output: the formation's commands as setpoints for external autopilots, one vehicle per link.

This module is the link itself (the connection, identity, heartbeats, setpoints, takeover) and the
streamer over all links; what it uses lives apart and is re-exported here under the old names:
the URL and system-id grammar in :mod:`fwformation.io.mavlink_urls`, the quaternion maths in
:mod:`fwformation.geometry.frames` (``euler_to_quat``, ``quat_to_R``), the throttle loop in
:mod:`fwformation.io.throttle` (its PI law :func:`fwformation.sim.pi.pi_step`) and the attitude
shaping in :mod:`fwformation.io.attitude_targets`. The streamer over every vehicle's link and the
run's MAVLink session are :mod:`fwformation.io.mavlink_stream`.

Links
    One URL per vehicle, in agent order: ``udpin:HOST:PORT`` (listen; replies
    go to whoever sent to us), ``udpout:HOST:PORT`` (send to a peer), ``udp:``
    (= ``udpin``) or ``tcp:HOST:PORT`` (connect). Nothing is broadcast:
    ``udpbcast:``, ``mcast:`` and broadcast addresses are refused. The
    defaults are loopback and follow the SITLs' own conventions: PX4 sends its
    offboard-API link to UDP 14540+i (instance i) and expects the API to listen
    there, so ``udpin:127.0.0.1:14540+i``; ArduPilot's ``sim_vehicle.py -I i``
    with MAVProxy outputs to 14550+10i, so ``udpin:127.0.0.1:14550+10i``.
    ``--mavlink URL --mavlink-stride K`` gives vehicle i the port of URL plus K*i.

Identity
    Each vehicle's link has its own system id (``--mavlink-sysid``: a list, or
    one number for the first vehicle and +1 for each next one; else adopted
    from the first autopilot HEARTBEAT heard on that link; else 1+i with a
    warning). We speak as that system id with component 191
    (MAV_COMP_ID_ONBOARD_COMPUTER), like a companion computer of that vehicle,
    and target its autopilot (component 1, or the one whose heartbeat we
    heard). HEARTBEAT at 1 Hz: MAV_TYPE_ONBOARD_CONTROLLER (18),
    MAV_AUTOPILOT_INVALID (8), MAV_STATE_ACTIVE.

Profiles (``--autopilot``) and setpoint forms (``--mavlink-setpoint``)
    Every form is SET_ATTITUDE_TARGET at ``--mavlink-rate``; ``q`` carries
    the roll and pitch targets of :class:`AttitudeTargets`: the bank is the
    coordinated-turn bank ``atan(V psi_dot / g)`` for the commanded heading
    rate (a fixed wing turns by banking: the controlled frame's own roll is
    not a bank angle), the pitch target integrates the commanded pitch rate
    (Euler kinematics of the commanded twist, kept within 0.35 rad of the
    present flight-path angle) plus the measured angle of attack, both within
    the autopilot's limits, and an integral of the turn-rate error (measured:
    the course rate of the frame's x axis) corrects the bank for an airframe
    that turns slower or faster than ``g tan(phi) / V``. ``thrust`` 0..1 comes
    from our own airspeed loop
    (:class:`ThrottleLoop`: trim throttle for the commanded speed, PI on the
    speed error, climb feed-forward).

    ``px4``, form ``attitude`` (the default): type_mask 0x07 (body rates
    ignored): ``q`` = (bank, pitch, present heading; PX4's fixed-wing
    attitude controller ignores the yaw and coordinates the turn itself) and
    ``thrust``. Form ``rates``: type_mask 0x80 (attitude ignored), the
    commanded twist's rates as body rates FRD in rad/s, and ``thrust``; PX4's
    fixed-wing rate loop follows them loosely (docs/sitl.md).

    ``ardupilot``, form ``attitude`` (the default): ArduPlane uses
    SET_ATTITUDE_TARGET only in GUIDED. With the attitude bit clear it reads
    roll, pitch **and yaw** out of ``q`` and feeds the yaw to the rudder as a
    commanded deflection (centidegrees of a +-4500 servo range), bypassing
    its yaw damper; with the attitude bit set, the rate-ignore bits say which
    of roll, pitch, yaw it takes from ``q`` (ArduPlane's own convention, its
    GCS_Mavlink.cpp). We send type_mask 0x84 (attitude and yaw-rate bits
    set, throttle bit clear): roll and pitch from ``q``, the yaw and rudder
    left to ArduPlane's yaw controller, and ``thrust`` as its throttle
    (applied while its TRIM_THROTTLE > 1). Form ``attitude-tecs``: type_mask
    0x47 (rates and throttle ignored) with ``q`` = (bank, pitch, 0): the zero
    yaw is a neutral rudder; ArduPlane's TECS flies the throttle to the
    airspeed sent as COMMAND_LONG MAV_CMD_DO_CHANGE_SPEED (178; param1 0 =
    airspeed, param2 m/s, param3 -1 = throttle unchanged) within
    AIRSPEED_MIN..MAX (ArduPlane refuses a speed outside it), at most 2 Hz,
    only on a change above 0.2 m/s and every 5 s. TECS then balances the
    total energy about its loiter altitude while we hold the pitch: on
    ArduPlane SITL the airspeed runs away (docs/sitl.md); the form is kept
    for comparison.

Time
    ``time_boot_ms`` is the simulation time in ms modulo 2^32. Setpoints go at
    ``--mavlink-rate`` (default 50 Hz, at most the control rate 1/dt) on the
    simulation clock; with ``--realtime`` that clock is paced to the wall
    clock, and with ``--backend mavlink`` it is the vehicles' own clock
    (their ``time_boot_ms``, :mod:`fwformation.backends.mavlink`), so a SITL
    run faster than real time gets the same setpoint rate in its time.

Signing (``--mavlink-signing-key FILE``, :mod:`fwformation.io.mavlink_signing`)
    Every message we send is signed with the 32-byte key (link id = the
    vehicle's index). With ``--mavlink-takeover`` (and the SITL fleet) the
    vehicle is first sent SETUP_SIGNING with that key, before it is armed
    (ArduPilot refuses it while armed).

Takeover (``--mavlink-takeover`` only)
    After the setpoint stream has run for 1 s (PX4 needs it before it accepts
    offboard), MAV_CMD_DO_SET_MODE with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and
    PX4's main mode OFFBOARD (6) or ArduPlane's GUIDED (15), repeated once a
    second until the autopilot's heartbeat shows the mode (at most 5 times).
    With a signing key, SETUP_SIGNING goes first, and only while the vehicle
    is disarmed. MAV_CMD_COMPONENT_ARM_DISARM only if that heartbeat says
    disarmed. Without the flag nothing changes a mode or arms. The whole
    take-off of SITL instances started by us is :mod:`fwformation.backends.sitl`.

pymavlink chooses MAVLink 1 or 2 once, when ``pymavlink.mavutil`` is first imported, from the
``MAVLINK20`` environment variable; this module imports it with the variable set for that import
only (:func:`_import_mavutil_v2`) and leaves the process environment as it found it.
"""

from __future__ import annotations

import errno
import logging
import math
import os
import socket
import time


def _import_mavutil_v2():
    """``pymavlink.mavutil`` speaking MAVLink 2, without changing the environment for good."""
    import sys

    if "pymavlink.mavutil" in sys.modules:
        from pymavlink import mavutil as mod

        return mod
    before = os.environ.get("MAVLINK20")
    os.environ["MAVLINK20"] = "1"
    try:
        from pymavlink import mavutil as mod
    finally:
        if before is None:
            del os.environ["MAVLINK20"]
        else:
            os.environ["MAVLINK20"] = before
    return mod


mavutil = _import_mavutil_v2()

from fwformation.constants import GRAVITY_MPS2  # noqa: E402
from fwformation.errors import MavlinkError  # noqa: E402
# the parts this module was split into, under their old names here too (one import for a user of the link)
from fwformation.geometry.frames import euler_to_quat, quat_to_R  # noqa: E402
from fwformation.io.attitude_targets import AttitudeTargets  # noqa: E402
from fwformation.io.mavlink_urls import LinkUrl, link_urls, parse_sysids, parse_url  # noqa: E402
from fwformation.io.throttle import ThrottleLoop  # noqa: E402

__all__ = [
    "COMPONENT_ID", "PROFILES", "FORMS", "MASK_PX4", "MASK_PX4_RATES", "MASK_ARDUPILOT", "MASK_ARDUPILOT_TECS", "form_mask",
    "MavlinkError", "LinkUrl", "parse_url", "link_urls", "parse_sysids", "open_link", "euler_to_quat", "quat_to_R",
    "ThrottleLoop", "AttitudeTargets", "VehicleLink", "time_boot_ms",
]

log = logging.getLogger(__name__)

mavlink = mavutil.mavlink
if getattr(mavlink, "WIRE_PROTOCOL_VERSION", "2.0") != "2.0":  # pragma: no cover - imported before us without MAVLINK20
    raise ImportError("pymavlink.mavutil was imported before fwformation.io.mavlink without MAVLINK20=1: it speaks MAVLink 1")

COMPONENT_ID = 191  # MAV_COMP_ID_ONBOARD_COMPUTER
PROFILES = ("px4", "ardupilot")
#: the setpoint forms each profile can send (the first is its default)
FORMS = {"px4": ("attitude", "rates"), "ardupilot": ("attitude", "attitude-tecs")}
MASK_PX4 = 0x07  # body rates ignored: q (roll, pitch; yaw ignored by PX4's fixed-wing controller) + thrust
MASK_PX4_RATES = 0x80  # attitude ignored: body rates + thrust
MASK_ARDUPILOT = 0x84  # attitude + yaw-rate bits: ArduPlane takes roll and pitch from q (not yaw); thrust applied
MASK_ARDUPILOT_TECS = 0x47  # rates (1|2|4) and throttle (0x40) ignored: q = roll, pitch and yaw (= rudder) from q
_MASKS = {("px4", "attitude"): MASK_PX4, ("px4", "rates"): MASK_PX4_RATES,
          ("ardupilot", "attitude"): MASK_ARDUPILOT, ("ardupilot", "attitude-tecs"): MASK_ARDUPILOT_TECS}
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_INVALID = 8
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_SET_MESSAGE_INTERVAL = 511
PX4_MAIN_MODE_OFFBOARD = 6
ARDUPLANE_MODE_GUIDED = 15
GRAVITY = GRAVITY_MPS2

SPEED_MIN_INTERVAL_S = 0.5  # DO_CHANGE_SPEED at most 2 Hz
SPEED_MIN_CHANGE_MPS = 0.2
SPEED_REFRESH_S = 5.0
PEER_LOST_S = 3.0


def form_mask(profile: str, form: str | None) -> tuple:
    """``(form, type_mask)`` of a profile's setpoint form (None: the profile's default); MavlinkError if it has no such form."""
    if profile not in PROFILES:
        raise MavlinkError(f"--autopilot: unknown profile {profile!r} (use px4 or ardupilot)")
    form = form or FORMS[profile][0]
    if form not in FORMS[profile]:
        why = {"rates": "ArduPlane ignores the body-rate fields of SET_ATTITUDE_TARGET",
               "attitude-tecs": "PX4 has no offboard attitude form that leaves the throttle to its own speed loop"}.get(form, "")
        raise MavlinkError(f"--mavlink-setpoint: {form!r} is not a form of the {profile} profile (use "
                           f"{' or '.join(FORMS[profile])}){': ' + why if why else ''}")
    return form, _MASKS[(profile, form)]


def time_boot_ms(t_s: float) -> int:
    """Simulation time as MAVLink ``time_boot_ms``: ms, modulo 2^32."""
    return int(round(t_s * 1000.0)) % (1 << 32)


def _probe_free(url: LinkUrl) -> None:
    """A udpin port that someone else holds: pymavlink's SO_REUSEADDR would share it silently."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind((url.host, url.port))
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            raise MavlinkError(f"{url}: UDP port {url.port} is already in use on {url.host}") from None
        raise MavlinkError(f"{url}: cannot listen: {exc.strerror or exc}") from None
    finally:
        s.close()


def open_link(url: LinkUrl, sysid: int, component: int = COMPONENT_ID):
    """A pymavlink connection speaking as (sysid, component); MavlinkError if it cannot open."""
    if url.scheme == "udpin":
        _probe_free(url)
    elif url.scheme == "udpout":
        try:
            socket.getaddrinfo(url.host, url.port, socket.AF_INET, socket.SOCK_DGRAM)
        except OSError:
            raise MavlinkError(f"{url}: unknown host {url.host!r}") from None
    try:
        if url.scheme == "tcp":
            conn = mavutil.mavtcp(f"{url.host}:{url.port}", source_system=sysid, source_component=component, retries=1)
        else:
            conn = mavutil.mavlink_connection(str(url), source_system=sysid, source_component=component)
    except OSError as exc:
        raise MavlinkError(f"{url}: cannot open the link: {exc.strerror or exc}") from None
    conn.mav.robust_parsing = True
    return conn



# ------------------------------------------------------------------ one vehicle's link
class VehicleLink:
    """One vehicle: its connection, identity, the peer it hears, its clock, and the profile's senders.

    Parameters
    ----------
    index, agent_id : int, str
        The agent's index and id.
    url : LinkUrl
        The link (opened here unless ``conn`` is given).
    profile : {"px4", "ardupilot"}
    sysid : int or None
        The vehicle's system id (None: adopted from its first autopilot HEARTBEAT).
    airframe_data : dict, optional
        Trim table and throttle gains for :class:`ThrottleLoop`.
    max_bank_rad : float
        Bank limit of the attitude targets.
    form : str, optional
        The setpoint form (:data:`FORMS`; default the profile's first).
    signing_key : bytes, optional
        Sign everything sent on this link with it.
    conn : pymavlink connection, optional
        An already open connection to use instead of opening ``url``.
    """

    def __init__(self, index: int, agent_id: str, url: LinkUrl, profile: str, sysid: int | None,
                 airframe_data: dict | None = None, max_bank_rad: float = math.radians(35.0), form: str | None = None,
                 signing_key: bytes | None = None, conn=None):
        self.form, self.mask = form_mask(profile, form)
        self.index, self.agent, self.url, self.profile = index, agent_id, url, profile
        self.sysid = sysid
        self.sysid_given = sysid is not None
        self.target_component = 1
        # until one is adopted, heartbeats carry the fallback id
        self.conn = conn if conn is not None else open_link(url, sysid or index + 1)
        if conn is not None:
            self.conn.mav.srcSystem, self.conn.mav.srcComponent = sysid or index + 1, COMPONENT_ID
            self.conn.mav.robust_parsing = True
        self.closed_by_peer = False
        if isinstance(self.conn, mavutil.mavtcp):  # pymavlink prints on every read after EOF: note it and stop reading
            self.conn.handle_eof = self.conn.handle_disconnect = self._peer_closed
        self.signing_key = signing_key
        if signing_key is not None:
            from fwformation.io.mavlink_signing import sign_link

            sign_link(self.conn, signing_key, index)
        self.peer_heartbeat_wall = None  # last autopilot heartbeat heard (wall time)
        self.peer_heartbeat = None
        self.peer_lost_warned = False
        self.latest = {}  # message type -> (wall time, message) of the peer
        self.acks = {}  # command -> (wall time, result) of the last COMMAND_ACK
        self.params = {}  # name -> (wall time, value) of PARAM_VALUE
        self.texts = []  # (wall time, severity, text) of STATUSTEXT, the last 50
        self.boot_ms = None  # the newest time_boot_ms heard from the vehicle (its clock)
        self.boot_wall = None  # wall time at which the clock last advanced
        self.clock_went_back = None  # (from_s, to_s) of the last time it went back more than 5 s: a restart or a wrap
        self.n_signed = 0  # messages from the vehicle that carried a signature
        self.sink = None  # a list to append every (vehicle clock s, message) heard to, if set
        self.throttle = ThrottleLoop(airframe_data or {})
        self.att = AttitudeTargets(max_bank_rad)
        self.yaw_in_q = "heading" if profile == "px4" else "zero"
        self.speed_limits = (0.0, math.inf)  # what the autopilot accepts as a speed command (ArduPlane AIRSPEED_MIN..MAX)
        self.last_speed = None  # (t, v) of the last DO_CHANGE_SPEED
        self.takeover_tries = 0
        self.takeover_next_t = None
        self.takeover_done = False
        self.armed_sent = False
        self.signing_sent = False
        self.stream_t0 = None

    # identity
    def set_sysid(self, sysid: int) -> None:
        """Speak as (and target) system id ``sysid`` (1..255) from now on."""
        self.sysid = sysid
        self.conn.mav.srcSystem = sysid

    def __str__(self) -> str:
        return f"{self.agent} ({self.url}, system id {self.sysid})"

    def _peer_closed(self) -> None:
        if not self.closed_by_peer:
            log.warning("%s: the vehicle closed the TCP connection", self)
        self.closed_by_peer = True

    @property
    def readable_socket(self):
        """The socket to wait on (select), or None (no socket, or closed by the peer)."""
        port = getattr(self.conn, "port", None)
        return None if self.closed_by_peer or port is None or not hasattr(port, "fileno") else port

    @property
    def clock_s(self):
        """The vehicle's clock (its newest ``time_boot_ms``) in s, or None before any message carried one."""
        return None if self.boot_ms is None else self.boot_ms / 1000.0

    # receiving
    def poll(self, now: float | None = None, limit: int = 500) -> int:
        """Drain what has arrived (non-blocking); returns the number of messages."""
        now = time.monotonic() if now is None else now
        n = 0
        while n < limit and not self.closed_by_peer:
            try:
                msg = self.conn.recv_match(blocking=False)
            except (OSError, ValueError):  # a refused port, a corrupt packet: nothing to read now
                break
            if msg is None:
                break
            n += 1
            mtype = msg.get_type()
            if mtype == "BAD_DATA":
                continue
            src_sys, src_comp = msg.get_srcSystem(), msg.get_srcComponent()
            if mtype == "HEARTBEAT":
                if msg.autopilot == MAV_AUTOPILOT_INVALID or msg.type in (6, MAV_TYPE_ONBOARD_CONTROLLER):
                    continue  # a GCS or another companion, not the vehicle
                if self.sysid is None:
                    self.set_sysid(src_sys)
                    log.info("%s: adopted system id %d from the autopilot's HEARTBEAT", self.agent, src_sys)
                if src_sys != self.sysid:
                    continue
                self.target_component = src_comp
                self.peer_heartbeat_wall = now
                self.peer_heartbeat = msg
                if self.peer_lost_warned:
                    log.warning("%s: the autopilot's HEARTBEAT is back", self)
                    self.peer_lost_warned = False
            elif self.sysid is not None and src_sys != self.sysid:
                continue
            if getattr(msg, "_signed", False):
                self.n_signed += 1
            tb = getattr(msg, "time_boot_ms", None)
            if tb is not None and mtype != "SET_ATTITUDE_TARGET":
                if self.boot_ms is None or tb > self.boot_ms:
                    self.boot_ms, self.boot_wall = int(tb), now
                elif tb < self.boot_ms - 5000:  # its clock went back: a restart
                    log.warning("%s: the vehicle's clock went back from %.1f s to %.1f s (restarted?)", self, self.boot_ms / 1e3, tb / 1e3)
                    self.clock_went_back = (self.boot_ms / 1e3, tb / 1e3)
                    self.boot_ms, self.boot_wall = int(tb), now
            if mtype == "COMMAND_ACK":
                self.acks[msg.command] = (now, msg.result)
            elif mtype == "PARAM_VALUE":
                name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode("ascii", "replace")
                self.params[name.rstrip("\x00")] = (now, float(msg.param_value))
            elif mtype == "STATUSTEXT":
                self.texts = self.texts[-49:] + [(now, msg.severity, msg.text)]
                log.debug("%s: %s", self.agent, msg.text)
            self.latest[mtype] = (now, msg)
            if self.sink is not None:
                self.sink.append((self.clock_s, msg))
        return n

    # sending
    def heartbeat(self) -> None:
        """Send one HEARTBEAT: MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, MAV_STATE_ACTIVE."""
        self.conn.mav.heartbeat_send(MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE)

    def send_rates(self, t: float, omega, thrust: float) -> None:
        """SET_ATTITUDE_TARGET with type_mask 0x80: body rates (rad/s, FRD) and thrust 0..1."""
        self.conn.mav.set_attitude_target_send(
            time_boot_ms(t), self.sysid, self.target_component, MASK_PX4_RATES, [1.0, 0.0, 0.0, 0.0],
            float(omega[0]), float(omega[1]), float(omega[2]), float(thrust))

    def send_attitude(self, t: float, q, thrust: float = 0.0, mask: int | None = None) -> None:
        """SET_ATTITUDE_TARGET with ``q`` (w, x, y, z), zero rates, and thrust 0..1 (used unless the mask's bit 6 is set)."""
        self.conn.mav.set_attitude_target_send(
            time_boot_ms(t), self.sysid, self.target_component, self.mask if mask is None else int(mask),
            [float(c) for c in q], 0.0, 0.0, 0.0, float(thrust))

    def command(self, cmd: int, *params) -> None:
        """Send COMMAND_LONG ``cmd`` to the vehicle's autopilot with up to 7 params (the rest 0)."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(self.sysid, self.target_component, cmd, 0, *p)

    def maybe_speed(self, t: float, v: float) -> bool:
        """DO_CHANGE_SPEED when the speed changed (> 0.2 m/s), at most 2 Hz, and every 5 s; True if sent.

        The speed is clamped to ``speed_limits`` (ArduPlane refuses one outside AIRSPEED_MIN..MAX).
        """
        v = min(max(float(v), self.speed_limits[0]), self.speed_limits[1])
        last = self.last_speed
        if last is not None:
            dt = t - last[0]
            if dt < SPEED_MIN_INTERVAL_S - 1e-9:
                return False
            if abs(v - last[1]) <= SPEED_MIN_CHANGE_MPS and dt < SPEED_REFRESH_S - 1e-9:
                return False
        self.command(MAV_CMD_DO_CHANGE_SPEED, 0, v, -1, 0)
        self.last_speed = (t, v)
        return True

    def takeover_step(self, t: float) -> str | None:
        """The mode change (and arming if needed) once the stream has run 1 s; returns what was sent."""
        if self.takeover_done or self.stream_t0 is None or t - self.stream_t0 < 1.0:
            return None
        hb = self.peer_heartbeat
        want = PX4_MAIN_MODE_OFFBOARD if self.profile == "px4" else ARDUPLANE_MODE_GUIDED
        if hb is not None:
            mode = (hb.custom_mode >> 16) & 0xFF if self.profile == "px4" else hb.custom_mode
            if mode == want:
                self.takeover_done = True
                log.info("%s: the autopilot is in %s", self, "OFFBOARD" if self.profile == "px4" else "GUIDED")
                return None
        if self.takeover_next_t is not None and t < self.takeover_next_t:
            return None
        if self.takeover_tries >= 5:
            self.takeover_done = True
            log.warning("%s: the autopilot did not switch to %s after 5 requests", self,
                        "OFFBOARD" if self.profile == "px4" else "GUIDED")
            return None
        sent = "mode"
        disarmed = hb is not None and not (hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        if self.signing_key is not None and not self.signing_sent:
            self.signing_sent = True
            if disarmed:
                self.setup_signing()
                sent = "signing+mode"
            else:
                log.warning("%s: armed already: SETUP_SIGNING not sent (ArduPilot refuses it while armed); "
                            "our messages are signed, the vehicle checks them only if it holds the key", self)
        if disarmed and not self.armed_sent:
            self.command(MAV_CMD_COMPONENT_ARM_DISARM, 1)
            self.armed_sent = True
            sent = sent.replace("mode", "arm+mode")
        self.command(MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, want, 0)
        self.takeover_tries += 1
        self.takeover_next_t = t + 1.0
        return sent

    def setup_signing(self) -> None:
        """Send the vehicle SETUP_SIGNING with our key; our own signing clock restarts at its timestamp."""
        from fwformation.io.mavlink_signing import send_setup_signing, sign_link

        ts = send_setup_signing(self.conn, self.sysid, self.target_component, self.signing_key)
        sign_link(self.conn, self.signing_key, self.index, timestamp=ts + 1)

    def close(self) -> None:
        """Close the connection (an OSError on closing is ignored)."""
        try:
            self.conn.close()
        except OSError:  # pragma: no cover
            pass
