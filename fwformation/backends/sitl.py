"""The SITL fleet: one ArduPlane or PX4 software-in-the-loop instance per agent, started, taken off and handed over.

``fwformation run SCENARIO --backend mavlink --autopilot ardupilot|px4 --sitl [PATH]
[--sitl-speedup K] [--sitl-defaults FILE]``. PATH is the ArduPlane binary or
PX4's ``bin/px4``; a bare ``--sitl`` takes it from ``FWFORMATION_ARDUPLANE`` /
``FWFORMATION_PX4``. Nothing of the SITL builds is part of fwformation.

Instances
    Agent i is instance i with system id i+1, in its own working directory
    ``OUT/sitl/<agent>/`` (its output in ``sitl.log``). Each is started by
    this process in its own process group and with PR_SET_PDEATHSIG (it gets
    SIGTERM if we die; ArduPlane also exits by itself when its parent dies),
    and stopped by its own pid and group -- SIGTERM, then SIGKILL after 5 s --
    at the end of the run, on a fault, on Ctrl-C and on SIGTERM (which the
    fleet turns into the same clean interruption as Ctrl-C while it runs),
    with an ``atexit`` hook as the last resort.

    *ArduPlane*: ``arduplane --model plane --speedup K --home LAT,LON,ALT,HDG
    --defaults PARM --base-port B --rc-in-port B+5 -I0 --sysid i+1``, where
    PARM is the ``plane.parm`` beside the binary unless ``--sitl-defaults``
    names another. We connect to serial0 (TCP B: the instance's clock starts
    with that connection) and then fly on serial1 (TCP B+2): ArduPilot trusts
    channel 0 as a USB port and accepts anything there, signed or not, so
    signing means something only on the other links.

    *PX4*: ``bin/px4 -d -i N -w DIR ETC`` with ``PX4_SIM_MODEL=sihsim_airplane``,
    ``PX4_SIMULATOR=sihsim``, ``PX4_SIM_SPEED_FACTOR=K``, ``PX4_HOME_LAT/LON/ALT``;
    N is a free PX4 instance number (its ``/tmp/px4_lock-N`` not held, and
    claimed against other fwformation runs by ``/tmp/fwformation-px4-N.lock``). A
    directory ``DIR/px4-path`` goes first on its PATH with links to ``bin/px4``
    for its ``px4-*`` commands (a copied build keeps them as plain files), a
    ``px4-rc.mavlink`` that starts only the offboard link (PX4 on UDP B, sending
    to us on UDP B+1) and a ``px4-rc.params`` with MAV_SYS_ID i+1, SDLOG_MODE
    -1 (no logs) and the lines of ``--sitl-defaults`` (``NAME VALUE``).

    Ports come from a range below the kernel's ephemeral range (which the
    rest of the test suite binds), each block of 10 probed free first and
    claimed for the fleet's life by ``/tmp/fwformation-sitl-ports-B.lock``, so
    concurrent runs on one machine never share a block.

Homes
    Each instance's home is its agent's ideal slot at t = 0 projected onto the
    ground (the NED origin's altitude), about the 6-DOF backend's origin
    (47.397742 N, 8.545594 E), headed along the reference's initial course:
    the fleet takes off as the formation it is to fly, side by side and
    staggered as the slots are, all at the same moment. (ArduPlane takes the
    heading from ``--home``; PX4's SIH starts facing north, so with another
    course its aircraft turn onto it in the hold.)

The take-over, reported line by line
    ArduPlane: connect, telemetry (MAV_CMD_SET_MESSAGE_INTERVAL per message,
    acknowledged), pre-arm (SYS_STATUS health bit PREARM_CHECK and a 3-D GPS
    fix), signing (SETUP_SIGNING, if a key is given; the vehicle's own messages
    then carry signatures), parameters (its limits read; TKOFF_ALT = the slot's
    altitude, TKOFF_DIST 5 km so the climb-out stays straight, LOG_BITMASK 0,
    each confirmed by PARAM_VALUE), TAKEOFF mode, then -- all together -- arm,
    climb (within 5 m of TKOFF_ALT), GUIDED with our hold setpoints already
    streaming.

    PX4: connect, telemetry, ready (pre-arm health, GPS), signing (sent; this
    PX4 build does not sign back, which is reported), parameters (limits
    read), then together: arm, NAV_TAKEOFF to the slot's altitude, loiter
    (AUTO.LOITER reached at altitude), stream (our hold setpoints for 1.5 s),
    OFFBOARD.

    Hold: every vehicle in GUIDED/OFFBOARD flies our own course, altitude and
    speed hold (its slot's course, altitude and speed) until all of them
    have been within 5 m, 8 deg and 1.5 m/s of it for 3 s of their time;
    then the aircraft are handed to the formation controller and the
    formation's reference starts (t = 0). A step that fails or times out (in
    the vehicle's own time), a process that exits, a vehicle that goes
    silent: :class:`SitlFault` naming the vehicle and the step; the run ends
    with exit 3 and every instance is stopped.
"""

from __future__ import annotations

import atexit
import ctypes
import fcntl
import logging
import math
import os
import select
import signal
import socket
import subprocess
import threading
import time
from pathlib import Path

import numpy as np

from fwformation.io.mavlink import (ARDUPLANE_MODE_GUIDED, COMPONENT_ID, MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_DO_CHANGE_SPEED,
                          MAV_CMD_DO_SET_MODE, MAV_CMD_SET_MESSAGE_INTERVAL, PX4_MAIN_MODE_OFFBOARD, AttitudeTargets,
                          LinkUrl, MavlinkError, ThrottleLoop, VehicleLink, euler_to_quat, mavlink, mavutil, quat_to_R)
from fwformation.errors import SimulationFault

__all__ = ["ENV_VARS", "SitlFault", "SitlFleet", "plan_fleet", "resolve_binary", "throttle_data", "slot_starts"]

log = logging.getLogger(__name__)

ENV_VARS = {"ardupilot": "FWFORMATION_ARDUPLANE", "px4": "FWFORMATION_PX4"}
NAMES = {"ardupilot": "ArduPlane", "px4": "PX4"}
GRAVITY = 9.80665
PORT_RANGE = (23000, 32000)  # below the usual ephemeral range (32768-60999); checked against the kernel's at start
MAV_CMD_NAV_TAKEOFF = 22
ARDUPLANE_MODE_TAKEOFF = 13
PX4_MAIN_AUTO, PX4_SUB_TAKEOFF, PX4_SUB_LOITER = 4, 2, 3
PREARM_BIT = 0x10000000  # MAV_SYS_STATUS_PREARM_CHECK
#: telemetry asked of every vehicle (message id, Hz of its own time)
STREAMS = ((31, 20.0, "ATTITUDE_QUATERNION"), (33, 20.0, "GLOBAL_POSITION_INT"), (74, 5.0, "VFR_HUD"),
           (1, 1.0, "SYS_STATUS"), (24, 1.0, "GPS_RAW_INT"))
HOLD_RATE_HZ = 20.0  # hold setpoints, in the vehicle's time (ArduPlane drops them after 3 s, PX4 after COM_OF_LOSS_T)
#: throttle-loop gains for the SITL airframes (tuned on the builds in ../shared/sitl, docs/sitl.md)
THROTTLE_GAINS = {"ardupilot": {"thr_kp": 0.08, "thr_ki": 0.04, "thr_climb_ff": 1.0},
                  "px4": {"thr_kp": 0.12, "thr_ki": 0.06, "thr_climb_ff": 1.0}}
STOP_GRACE_S = 5.0


class SitlFault(SimulationFault):
    """A SITL vehicle failed a take-over step (or died): names the vehicle and the step."""

    def __init__(self, agent: str, step: str, message: str):
        super().__init__(f"{agent}: {step}: {message}", agent)
        self.step = step


# ------------------------------------------------------------------ finding and planning
def resolve_binary(autopilot: str, given: str | None) -> Path:
    """The SITL binary: ``--sitl PATH``, else the autopilot's environment variable; MavlinkError if unusable."""
    env = ENV_VARS[autopilot]
    text = given if given not in (None, "", "env") else os.environ.get(env)
    if not text:
        raise MavlinkError(f"--sitl: no binary given and {env} is not set (give --sitl PATH to the "
                           f"{'ArduPlane binary' if autopilot == 'ardupilot' else 'px4 binary, px4/bin/px4'})")
    p = Path(text).expanduser()
    if not p.is_file():
        raise MavlinkError(f"{p}: --sitl: no such file")
    if not os.access(p, os.X_OK):
        raise MavlinkError(f"{p}: --sitl: not executable")
    if autopilot == "px4":
        if not (p.parent.parent / "etc" / "init.d-posix" / "rcS").is_file():
            raise MavlinkError(f"{p}: --sitl: PX4's etc/init.d-posix/rcS is not beside bin/ ({p.parent.parent / 'etc'})")
    return p.resolve()


def slot_starts(scn):
    """Each agent's ideal slot at t = 0: NED positions (N, 3), course (N,) rad, speed (N,) m/s."""
    from fwformation.formation.ideal import ideal_formation
    from fwformation.geometry.frames import R_to_euler

    xi0 = scn.reference.twist(0.0)
    h, xi, _, _ = ideal_formation(scn, xi0)
    g = scn.reference.g0[None] @ h
    course = np.array([float(R_to_euler(gk[:3, :3])[2]) for gk in g])
    return g[:, :3, 3].copy(), course, np.asarray(xi[:, 3], dtype=float).copy()


def _read_defaults(path: Path) -> list:
    """``NAME VALUE`` lines of a PX4 --sitl-defaults file; MavlinkError naming the line otherwise."""
    out = []
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise MavlinkError(f"{path}: --sitl-defaults: cannot read: {exc.strerror or exc}") from None
    for no, line in enumerate(lines, 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.replace(",", " ").split()
        try:
            if len(parts) != 2 or not parts[0].replace("_", "").isalnum():
                raise ValueError
            float(parts[1])
        except ValueError:
            raise MavlinkError(f"{path}: line {no}: expected 'PARAM VALUE', got {line!r}") from None
        out.append((parts[0], parts[1]))
    return out


def plan_fleet(args, scn, key: bytes | None, form: str) -> "SitlFleet":
    """Validate the --sitl flags of ``fwformation run`` and plan the fleet (nothing started yet)."""
    from fwformation.constants import ORIGIN_ALT_M, ORIGIN_LAT_DEG, ORIGIN_LON_DEG

    autopilot = args.autopilot
    binary = resolve_binary(autopilot, args.sitl)
    speedup = 1.0 if getattr(args, "sitl_speedup", None) is None else float(args.sitl_speedup)
    if not (speedup > 0 and math.isfinite(speedup)) or speedup > 50:
        raise MavlinkError(f"--sitl-speedup: must be in (0, 50], got {speedup:g}")
    defaults = getattr(args, "sitl_defaults", None)
    extra_params = []
    if autopilot == "ardupilot":
        dpath = Path(defaults) if defaults else binary.parent / "plane.parm"
        if not dpath.is_file():
            raise MavlinkError(f"{dpath}: --sitl-defaults: no such file" if defaults else
                               f"{dpath}: ArduPlane's model defaults are not beside the binary; give --sitl-defaults FILE")
        defaults = dpath.resolve()
    elif defaults:
        extra_params = _read_defaults(Path(defaults))
        defaults = Path(defaults).resolve()
    if getattr(args, "mavlink_rate", 20.0) < 2.0:
        raise MavlinkError("--mavlink-rate: at least 2 Hz with --sitl (ArduPlane drops setpoints after 3 s, PX4 after 1 s)")
    out_dir = Path(args.out or os.path.join("out", scn.name))
    pos, course, speed = slot_starts(scn)
    alt = -pos[:, 2] + ORIGIN_ALT_M  # above the ground, which is at the origin's altitude
    if np.any(alt < 20.0):
        k = int(np.argmin(alt))
        raise MavlinkError(f"{scn.source}: agents[{k}]: starts {alt[k]:.0f} m above the ground; a SITL take-off needs 20 m at least")
    return SitlFleet(autopilot, binary, defaults, speedup, [a.id for a in scn.agents], pos, course, speed, key, form,
                     (ORIGIN_LAT_DEG, ORIGIN_LON_DEG, ORIGIN_ALT_M), out_dir, extra_params)


def throttle_data(autopilot: str, params: dict) -> dict:
    """Trim table and gains for :class:`~fwformation.io.mavlink.ThrottleLoop` from the autopilot's parameters.

    The trim throttle at the cruise speed (ArduPlane TRIM_THROTTLE % at
    AIRSPEED_CRUISE, PX4 FW_THR_TRIM at FW_AIRSPD_TRIM) scaled as ``(v/v_trim)^2``
    (level flight, drag ~ v^2); the loop's integrator takes up the rest (PX4's
    SIH airframe needs more than its FW_THR_TRIM says: docs/sitl.md).
    """
    if autopilot == "ardupilot":
        v_trim, thr = params.get("AIRSPEED_CRUISE", 22.0), params.get("TRIM_THROTTLE", 50.0) / 100.0
    else:
        v_trim, thr = params.get("FW_AIRSPD_TRIM", 15.0), params.get("FW_THR_TRIM", 0.6)
    vs = np.linspace(0.4 * v_trim, 1.6 * v_trim, 13)
    trims = [{"airspeed_mps": float(v), "throttle": float(min(max(thr * (v / v_trim) ** 2, 0.0), 1.0))} for v in vs]
    return {"autopilot": dict(THROTTLE_GAINS[autopilot]), "trims": trims}


# ------------------------------------------------------------------ ports and processes
def _port_free(port: int, kind: int) -> bool:
    s = socket.socket(socket.AF_INET, kind)
    try:
        s.bind(("0.0.0.0", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


_claimed_lock = threading.Lock()
_claimed: dict = {}  # port blocks of live fleets of this process: base -> the claim file's descriptor
CLAIM_DIR = Path("/tmp")  # where PX4 keeps its px4_lock-N; our claim files sit beside them


def claim_file(name: str):
    """An exclusive, non-blocking ``flock`` on ``CLAIM_DIR/name``, held for the life of the descriptor.

    Two fwformation processes that probe the same free port block or PX4
    instance number at the same moment would otherwise both take it (a probe
    is not a reservation). The lock is per open file description, so a second
    claim fails in this process too, and it goes when its holder dies.

    Returns
    -------
    int or None
        The open descriptor (close it to release), or None if another
        holder has it (or the directory cannot be written).
    """
    try:
        fd = os.open(CLAIM_DIR / name, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    return fd


def _ephemeral_low() -> int:
    try:
        with open("/proc/sys/net/ipv4/ip_local_port_range") as fh:
            return int(fh.read().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768


def _claim_block(tcp: tuple, udp: tuple) -> int:
    """A free block base B (multiple of 10) with B+tcp free for TCP and B+udp free for UDP, claimed across processes."""
    hi = min(PORT_RANGE[1], _ephemeral_low()) - 10
    with _claimed_lock:
        for base in range(PORT_RANGE[0], hi, 10):
            if base in _claimed:
                continue
            fd = claim_file(f"fwformation-sitl-ports-{base}.lock")
            if fd is None:  # another fwformation run holds it
                continue
            if all(_port_free(base + d, socket.SOCK_STREAM) for d in tcp) and all(_port_free(base + d, socket.SOCK_DGRAM) for d in udp):
                _claimed[base] = fd
                return base
            os.close(fd)
    raise MavlinkError(f"--sitl: no free block of ports in {PORT_RANGE[0]}..{hi}")


def _release_block(base) -> None:
    with _claimed_lock:
        fd = _claimed.pop(base, None)
    if fd is not None:
        os.close(fd)


def _px4_instance_free(n: int) -> bool:
    path = CLAIM_DIR / f"px4_lock-{n}"
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        fcntl.flock(fd, fcntl.LOCK_UN)
        return True
    except OSError:
        return False
    finally:
        os.close(fd)


def claim_px4_instance(first: int, taken: set) -> tuple:
    """A PX4 instance number N >= first, not in ``taken``, not running (``px4_lock-N`` free) and not claimed.

    PX4 takes its own lock only once it runs, so between our probe and its
    start another fwformation run could pick the same N; the claim file
    ``fwformation-px4-N.lock`` (see :func:`claim_file`) closes that gap.

    Returns
    -------
    (int, int)
        N and the claim's descriptor (close it when the instance stops).

    Raises
    ------
    LookupError
        If none of the 100 numbers from ``first`` is free.
    """
    for n in range(first, first + 100):
        if n in taken:
            continue
        fd = claim_file(f"fwformation-px4-{n}.lock")
        if fd is None:
            continue
        if _px4_instance_free(n):
            return n, fd
        os.close(fd)
    raise LookupError("no free PX4 instance number (/tmp/px4_lock-N all held)")


_libc = None


def _child_setup():  # pragma: no cover - runs in the child between fork and exec
    """In the child: SIGTERM when the thread that started it dies (Linux PR_SET_PDEATHSIG)."""
    if _libc is not None:
        _libc.prctl(1, signal.SIGTERM)


def _load_libc():
    global _libc
    if _libc is None:
        try:
            _libc = ctypes.CDLL("libc.so.6", use_errno=True)
        except OSError:  # pragma: no cover - not glibc: the atexit hook and signal handlers remain
            _libc = False
    return _libc or None


class _Instance:
    """One SITL process and our link to it."""

    def __init__(self, fleet, index: int, agent: str):
        self.fleet = fleet
        self.index, self.agent, self.sysid = index, agent, index + 1
        self.workdir = fleet.out_dir / "sitl" / agent
        self.proc = None
        self.base = None
        self.link = None
        self.log_path = self.workdir / "sitl.log"
        self.exit_code = None

    @property
    def name(self) -> str:
        return f"{self.agent} ({NAMES[self.fleet.autopilot]} #{self.index}, system id {self.sysid})"

    def _spawn(self, argv, env=None) -> None:
        self.workdir.mkdir(parents=True, exist_ok=True)
        _load_libc()
        with open(self.log_path, "wb") as logf:
            self.proc = subprocess.Popen([str(a) for a in argv], cwd=self.workdir, env=env, stdin=subprocess.DEVNULL,
                                         stdout=logf, stderr=subprocess.STDOUT, start_new_session=True,
                                         preexec_fn=_child_setup, close_fds=True)

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self) -> None:
        """SIGTERM to the instance's process group, SIGKILL after a grace period; reaps it."""
        p = self.proc
        if p is None:
            return
        if p.poll() is None:
            for sig, grace in ((signal.SIGTERM, STOP_GRACE_S), (signal.SIGKILL, 5.0)):
                try:
                    os.killpg(p.pid, sig)  # its own group (start_new_session): the px4 shell children too
                except ProcessLookupError:
                    break
                except PermissionError:  # pragma: no cover
                    p.send_signal(sig)
                try:
                    p.wait(grace)
                    break
                except subprocess.TimeoutExpired:
                    continue
        else:
            try:  # the process is gone; anything left in its group goes too
                os.killpg(p.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        self.exit_code = p.poll()
        if self.link is not None:
            self.link.close()
        elif getattr(self, "conn", None) is not None:
            self.conn.close()
        if self.base is not None:
            _release_block(self.base)
            self.base = None


class _ArduPlane(_Instance):
    def start(self) -> None:
        f = self.fleet
        self.base = _claim_block(tcp=(0, 2, 3), udp=(5,))
        lat, lon, alt, hdg = f.homes[self.index]
        argv = [f.binary, "--model", "plane", "--speedup", f"{f.speedup:g}", "--home", f"{lat:.8f},{lon:.8f},{alt:.2f},{hdg:.2f}",
                "--defaults", f.defaults, "--base-port", self.base, "--rc-in-port", self.base + 5, "-I0", "--sysid", self.sysid]
        self._spawn(argv)
        self.url = LinkUrl("tcp", "127.0.0.1", self.base + 2)

    def _tcp(self, port: int, deadline: float):
        while True:
            if not self.alive():
                raise SitlFault(self.agent, "connect", f"the SITL process exited (code {self.proc.poll()}); see {self.log_path}")
            try:
                return mavutil.mavtcp(f"127.0.0.1:{port}", source_system=self.sysid, source_component=COMPONENT_ID, retries=0)
            except OSError:
                if time.monotonic() > deadline:
                    raise SitlFault(self.agent, "connect", f"nothing accepts on TCP {port} after "
                                    f"{self.fleet.connect_timeout_s:g} s") from None
                time.sleep(0.05)

    def connect(self) -> None:
        deadline = time.monotonic() + self.fleet.connect_timeout_s
        c0 = self._tcp(self.base, deadline)  # serial0: its clock starts once a client is there
        try:
            hb = c0.recv_match(type="HEARTBEAT", blocking=True, timeout=max(deadline - time.monotonic(), 1.0))
            if hb is None:
                raise SitlFault(self.agent, "connect", f"no HEARTBEAT on serial0 (TCP {self.base})")
        finally:
            c0.close()
        self.conn = self._tcp(self.base + 2, deadline)  # serial1: where signing counts


class _PX4(_Instance):
    def start(self) -> None:
        f = self.fleet
        self.base = _claim_block(tcp=(), udp=(0, 1))
        try:
            self.px4_n, self._px4_claim = claim_px4_instance(f.px4_first_instance, f.px4_taken)
        except LookupError as exc:
            raise SitlFault(self.agent, "start", str(exc)) from None
        f.px4_taken.add(self.px4_n)
        self.url = LinkUrl("udpin", "127.0.0.1", self.base + 1)
        # our end listens before PX4 starts sending
        self.conn = mavutil.mavlink_connection(str(self.url), source_system=self.sysid, source_component=COMPONENT_ID)
        shim = self.workdir / "px4-path"
        shim.mkdir(parents=True, exist_ok=True)
        bindir = f.binary.parent
        for entry in sorted(bindir.iterdir()):
            if entry.name.startswith("px4-"):
                target = entry if entry.name.endswith(".sh") else f.binary
                link = shim / entry.name
                if not link.exists():
                    link.symlink_to(target)
        (shim / "px4-rc.mavlink").write_text(
            "#!/bin/sh\n# fwformation: the offboard/API link only, on the ports this run chose\n"
            f"mavlink start -u {self.base} -o {self.base + 1} -r 4000000 -f -m minimal\n", encoding="utf-8")
        lines = ["#!/bin/sh", "# fwformation: this instance's parameters", f"param set MAV_SYS_ID {self.sysid}", "param set SDLOG_MODE -1"]
        lines += [f"param set {k} {v}" for k, v in f.extra_params]
        (shim / "px4-rc.params").write_text("\n".join(lines) + "\n", encoding="utf-8")
        lat, lon, alt, _ = f.homes[self.index]
        env = dict(os.environ, PATH=f"{shim}:{os.environ.get('PATH', '/usr/bin:/bin')}", PX4_SIM_MODEL="sihsim_airplane",
                   PX4_SIMULATOR="sihsim", PX4_SIM_SPEED_FACTOR=f"{f.speedup:g}", PX4_HOME_LAT=f"{lat:.8f}",
                   PX4_HOME_LON=f"{lon:.8f}", PX4_HOME_ALT=f"{alt:.2f}")
        self._spawn([f.binary, "-d", "-i", self.px4_n, "-w", self.workdir, bindir.parent / "etc"], env=env)

    def connect(self) -> None:
        deadline = time.monotonic() + self.fleet.connect_timeout_s
        while True:
            if not self.alive():
                raise SitlFault(self.agent, "connect", f"the SITL process exited (code {self.proc.poll()}); see {self.log_path}")
            m = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
            if m is not None and m.get_srcSystem() == self.sysid:
                return
            if time.monotonic() > deadline:
                raise SitlFault(self.agent, "connect", f"no HEARTBEAT on {self.url} within {self.fleet.connect_timeout_s:g} s")

    def stop(self) -> None:
        super().stop()
        self.fleet.px4_taken.discard(getattr(self, "px4_n", None))
        claim = getattr(self, "_px4_claim", None)
        if claim is not None:  # PX4 is gone: the number is free for other runs again
            os.close(claim)
            self._px4_claim = None
        try:
            (self.workdir / "dataman").unlink()  # PX4's 7.9 MB mission store, of no use afterwards
        except OSError:
            pass


# ------------------------------------------------------------------ the take-over
class _Step:
    """One take-over step of one vehicle: ``begin`` (re-sent every ``retry_s``), ``done`` polled, a timeout."""

    def __init__(self, name, done, begin=None, timeout_s=30.0, retry_s=1.0, barrier=False, detail=None):
        self.name, self.done, self.begin = name, done, begin
        self.timeout_s, self.retry_s, self.barrier, self.detail = timeout_s, retry_s, barrier, detail


class _Hold:
    """Our course, altitude and speed hold for a vehicle in GUIDED/OFFBOARD before the formation starts."""

    K_COURSE = 0.5  # 1/s: heading-rate command per rad of course error
    K_ALT = 0.3  # 1/s: climb rate per m of altitude error
    MAX_TURN_RADPS = 0.25
    MAX_GAMMA_RAD = math.radians(8.0)

    def __init__(self, veh):
        self.veh = veh
        self.alpha = None
        self.settled_since = None
        self.started = False

    def targets(self, dt: float):
        """(roll, pitch, thrust, errors) from the newest telemetry."""
        v = self.veh
        ln = v.link
        gp = ln.latest["GLOBAL_POSITION_INT"][1]
        att = ln.latest["ATTITUDE_QUATERNION"][1]
        hud = ln.latest.get("VFR_HUD")
        vel = np.array([gp.vx, gp.vy, gp.vz], dtype=float) * 0.01
        V = max(float(np.linalg.norm(vel)), 1.0)
        air = float(hud[1].airspeed) if hud is not None and hud[1].airspeed > 0 else V
        h = gp.alt * 1e-3 - v.fleet.origin[2]
        chi = math.atan2(vel[1], vel[0])
        gamma = math.asin(max(-1.0, min(1.0, -vel[2] / V)))
        from fwformation.geometry.frames import R_to_euler

        roll, pitch, _ = R_to_euler(quat_to_R((att.q1, att.q2, att.q3, att.q4)))
        a_meas = float(pitch) - gamma
        self.alpha = a_meas if self.alpha is None else self.alpha + min(dt / 2.0, 1.0) * (a_meas - self.alpha)
        e_chi = (v.course - chi + math.pi) % (2 * math.pi) - math.pi
        psi_dot = max(-self.MAX_TURN_RADPS, min(self.MAX_TURN_RADPS, self.K_COURSE * e_chi))
        bank = math.atan(air * psi_dot / GRAVITY)
        bank = max(-ln.att.max_bank, min(ln.att.max_bank, bank))
        e_h = v.alt - h
        g_cmd = math.atan(self.K_ALT * e_h / V)
        g_cmd = max(-self.MAX_GAMMA_RAD, min(self.MAX_GAMMA_RAD, g_cmd))
        pitch_t = max(ln.att.pitch_min, min(ln.att.pitch_max, g_cmd + self.alpha))
        thrust = ln.throttle.update(v.speed, air, math.sin(gamma), dt)
        return bank, pitch_t, thrust, (e_h, e_chi, v.speed - air, float(roll))


class _Vehicle:
    def __init__(self, fleet, inst, course, alt, speed):
        self.fleet, self.inst = fleet, inst
        self.agent = inst.agent
        self.course, self.alt, self.speed = float(course), float(alt), float(speed)
        self.link = None
        self.steps = []
        self.k = 0
        self.step_t0 = None
        self.next_begin = None
        self.hold = None
        self.next_sp = None
        self.next_hb = None
        self.last_hold_t = None
        self.hold_t0 = None
        self.signing_note = None
        self.wall0 = None
        self.ready_wall = None

    def vtime(self, now: float) -> float:
        """The vehicle's own time now (its newest time_boot_ms, else the wall clock scaled by the speedup)."""
        c = self.link.clock_s if self.link is not None else None
        if c is not None:
            return c
        return (now - self.wall0) * self.fleet.speedup


class SitlFleet:
    """The SITL instances of one run (see the module docstring); planned by :func:`plan_fleet`."""

    connect_timeout_s = 30.0  # wall: starting the processes and hearing them
    silent_after_s = 3.0  # of the vehicle's time without telemetry (scaled to wall by the speedup, at least 1 s)

    def __init__(self, autopilot, binary, defaults, speedup, ids, slot_pos, course, speed, key, form, origin, out_dir,
                 extra_params=(), report=None):
        from fwformation.geometry.frames import ned_to_geodetic

        self.autopilot, self.binary, self.defaults = autopilot, Path(binary), defaults
        self.speedup = float(speedup)
        self.ids = list(ids)
        self.key, self.form = key, form
        self.origin = tuple(float(x) for x in origin)
        self.out_dir = Path(out_dir)
        self.extra_params = list(extra_params)
        self.report = report or (lambda line: log.info("%s", line))
        lat0, lon0, alt0 = math.radians(origin[0]), math.radians(origin[1]), float(origin[2])
        self.homes = []
        for p, chi in zip(slot_pos, course):
            lat, lon, _ = ned_to_geodetic(np.array([p[0], p[1], 0.0]), lat0, lon0, alt0)
            self.homes.append((math.degrees(lat), math.degrees(lon), alt0, math.degrees(chi) % 360.0))
        self.alts = [float(-p[2]) for p in slot_pos]
        self.course, self.speeds = np.asarray(course, float), np.asarray(speed, float)
        cls = _ArduPlane if autopilot == "ardupilot" else _PX4
        self.instances = [cls(self, i, a) for i, a in enumerate(self.ids)]
        self.px4_first_instance = 0
        self.px4_taken = set()
        self.vehicles = []
        self.log = []  # (agent, step, detail, vehicle time) of every completed step
        self.started = False
        self.stopped = False
        self.handover_wall = None
        self._old_sigterm = None
        self._atexit = None

    # ------------------------------------------------------------ lifetime
    def _say(self, line: str) -> None:
        self.report(f"sitl: {line}")

    def launch(self, links: list) -> None:
        """Start every instance and connect to it; ``links`` (the streamer's list) gets their VehicleLinks."""
        if self.started:
            return
        self.started = True
        self._atexit = atexit.register(self.stop)
        # SIGTERM as a clean interruption, unless someone handles it already (the CLI does: fwformation.sim.stops,
        # which also keeps a signal from cutting the outputs short; its exit code is then 143)
        if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGTERM) in (signal.SIG_DFL, None):
            self._old_sigterm = signal.signal(signal.SIGTERM, self._on_sigterm)
        for inst in self.instances:
            try:
                inst.start()
            except OSError as exc:
                raise SitlFault(inst.agent, "start", f"cannot start {self.binary}: {exc.strerror or exc}") from None
            self._say(f"{inst.name}: started, pid {inst.proc.pid}, in {inst.workdir}")
        for inst in self.instances:
            inst.connect()
            name = self.ids[inst.index]
            ln = VehicleLink(inst.index, name, inst.url, self.autopilot, inst.sysid, form=self.form,
                             signing_key=None, conn=inst.conn)
            ln.signing_key = self.key  # signed from SETUP_SIGNING on (the vehicle has no key before)
            inst.link = ln
            links.append(ln)
            self._say(f"{inst.name}: connected on {inst.url}")

    def _on_sigterm(self, signum, frame):
        raise KeyboardInterrupt("SIGTERM")

    def stop(self) -> None:
        """Stop every instance we started (by its own pid and group); idempotent, safe from atexit."""
        if self.stopped or not self.started:
            return
        self.stopped = True
        for inst in self.instances:
            inst.stop()
        if self._old_sigterm is not None and threading.current_thread() is threading.main_thread():
            try:
                signal.signal(signal.SIGTERM, self._old_sigterm)
            except (ValueError, TypeError):  # pragma: no cover
                pass
            self._old_sigterm = None
        if self._atexit is not None:
            atexit.unregister(self.stop)
            self._atexit = None
        codes = ", ".join(f"{i.agent} {i.exit_code}" for i in self.instances if i.proc is not None)
        self._say(f"stopped every instance ({codes})")

    def pids(self) -> list:
        """Process ids of the SITL instances that are running (list of int)."""
        return [i.proc.pid for i in self.instances if i.proc is not None]

    def summary(self) -> dict:
        """The fleet for ``summary.json``: autopilot, binary, speed-up, defaults file and, per instance, agent, system id, pid, work directory, link URL, exit code and home (deg, m)."""
        return {
            "autopilot": self.autopilot, "binary": str(self.binary), "speedup": self.speedup,
            "defaults": None if self.defaults is None else str(self.defaults),
            "instances": [{"agent": i.agent, "system_id": i.sysid, "pid": i.proc.pid if i.proc else None,
                           "workdir": str(i.workdir), "url": str(getattr(i, "url", "")), "exit_code": i.exit_code,
                           "home": {"lat_deg": round(self.homes[i.index][0], 8), "lon_deg": round(self.homes[i.index][1], 8),
                                    "alt_m": self.homes[i.index][2], "heading_deg": round(self.homes[i.index][3], 3)}}
                          for i in self.instances],
            "takeover": [{"agent": a, "step": s, "detail": d, "vehicle_time_s": None if t is None else round(t, 2)}
                         for a, s, d, t in self.log],
        }

    # ------------------------------------------------------------ telemetry helpers
    def _wait_any(self, timeout: float) -> None:
        socks = [v.link.readable_socket for v in self.vehicles]
        socks = [s for s in socks if s is not None]
        if socks:
            try:
                select.select(socks, [], [], timeout)
            except (OSError, ValueError):
                time.sleep(timeout)
        else:
            time.sleep(timeout)

    @staticmethod
    def _param_request(ln, name: str) -> None:
        ln.conn.mav.param_request_read_send(ln.sysid, ln.target_component, name.encode("ascii"), -1)

    @staticmethod
    def _param_set(ln, name: str, value: float, ptype: int) -> None:
        ln.conn.mav.param_set_send(ln.sysid, ln.target_component, name.encode("ascii"), float(value), ptype)

    # ------------------------------------------------------------ the steps
    def _steps_common(self, v) -> list:
        ln = v.link
        pending = {"streams": set(m for m, _, _ in STREAMS)}

        def streams_begin(now):
            for mid, hz, _ in STREAMS:
                if mid in pending["streams"]:
                    ln.command(MAV_CMD_SET_MESSAGE_INTERVAL, mid, 1e6 / hz)

        def streams_done(now):
            got = {mid for mid, _, name in STREAMS if name in ln.latest}
            pending["streams"] -= got
            return not pending["streams"]

        return [_Step("telemetry", streams_done, streams_begin, timeout_s=20.0, retry_s=0.5,
                      detail=lambda: ", ".join(f"{n} {h:g} Hz" for _, h, n in STREAMS))]

    def _signing_steps(self, v) -> list:
        if self.key is None:
            return []
        ln = v.link
        state = {"n0": None}

        def begin(now):
            if state["n0"] is None:
                ln.setup_signing()
                state["n0"] = ln.n_signed
                state["t0"] = v.vtime(now)

        def done(now):
            if ln.n_signed > state["n0"] + 3:
                return True
            if self.autopilot == "px4" and v.vtime(now) - state["t0"] > 3.0:  # PX4 without signing: reported, not a fault
                v.signing_note = "the vehicle does not sign its messages: this PX4 build has no MAVLink signing (it accepts unsigned ones)"
                return True
            return False

        def detail():
            return v.signing_note or f"SETUP_SIGNING accepted: the vehicle signs its messages ({ln.n_signed} signed so far)"

        return [_Step("signing", done, begin, timeout_s=10.0, retry_s=1e9, detail=detail)]

    def _param_steps(self, v, read: tuple, write: tuple) -> list:
        ln = v.link
        steps = []

        def read_begin(now):
            for name in read:
                if name not in ln.params:
                    self._param_request(ln, name)

        def read_done(now):
            return all(name in ln.params for name in read)

        steps.append(_Step("parameters", read_done, read_begin, timeout_s=10.0, retry_s=1.0,
                           detail=lambda: ", ".join(f"{n} {ln.params[n][1]:g}" for n in read)))
        for name, value, ptype, optional in write:
            st = {}

            def w_begin(now, name=name, value=value, ptype=ptype, st=st):
                if name in ln.params or not optional or st.get("asked", 0) >= 2:
                    self._param_set(ln, name, value, ptype)
                else:  # an optional parameter: set only if this build has it
                    self._param_request(ln, name)
                st["asked"] = st.get("asked", 0) + 1

            def w_done(now, name=name, value=value, optional=optional, st=st):
                got = ln.params.get(name)
                if optional and got is None and st.get("asked", 0) >= 3:
                    st["absent"] = True
                    return True
                return got is not None and abs(got[1] - value) <= 1e-3 * max(1.0, abs(value)) and got[0] >= v.step_wall

            steps.append(_Step(f"{name} = {value:g}", w_done, w_begin, timeout_s=10.0, retry_s=1.0,
                               detail=lambda st=st: "not a parameter of this build: skipped" if st.get("absent") else "set"))
        return steps

    def _mode_is(self, ln, mode) -> bool:
        hb = ln.peer_heartbeat
        if hb is None:
            return False
        if self.autopilot == "px4":
            main, sub = (hb.custom_mode >> 16) & 0xFF, (hb.custom_mode >> 24) & 0xFF
            return (main, sub) == mode if isinstance(mode, tuple) else main == mode
        return hb.custom_mode == mode

    @staticmethod
    def _armed(ln) -> bool:
        hb = ln.peer_heartbeat
        return hb is not None and bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def _rel_alt(self, ln) -> float:
        gp = ln.latest.get("GLOBAL_POSITION_INT")
        return -math.inf if gp is None else gp[1].alt * 1e-3 - self.origin[2]

    def _steps_ardupilot(self, v) -> list:
        ln = v.link

        def prearm(now):
            s, g = ln.latest.get("SYS_STATUS"), ln.latest.get("GPS_RAW_INT")
            return s is not None and g is not None and bool(s[1].onboard_control_sensors_health & PREARM_BIT) and g[1].fix_type >= 3

        alt = round(v.alt, 2)
        steps = self._steps_common(v)
        steps.append(_Step("pre-arm checks", prearm, timeout_s=120.0, retry_s=1e9, detail=lambda: "passed, 3-D GPS fix"))
        steps += self._signing_steps(v)
        read = ("AIRSPEED_MIN", "AIRSPEED_MAX", "AIRSPEED_CRUISE", "TRIM_THROTTLE", "ROLL_LIMIT_DEG", "PTCH_LIM_MIN_DEG",
                "PTCH_LIM_MAX_DEG")
        write = (("TKOFF_ALT", alt, mavlink.MAV_PARAM_TYPE_REAL32, False), ("TKOFF_DIST", 5000.0, mavlink.MAV_PARAM_TYPE_REAL32, True),
                 ("LOG_BITMASK", 0.0, mavlink.MAV_PARAM_TYPE_INT32, False))
        steps += self._param_steps(v, read, write)
        steps.append(_Step("limits", lambda now: True, lambda now: self._apply_limits(v), timeout_s=5.0, detail=lambda: self._limits_text(v)))
        steps.append(_Step("TAKEOFF mode", lambda now: self._mode_is(ln, ARDUPLANE_MODE_TAKEOFF),
                           lambda now: ln.command(MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ARDUPLANE_MODE_TAKEOFF),
                           timeout_s=10.0, detail=lambda: "ok"))
        steps.append(_Step("ready to arm (all)", lambda now: True, barrier=True, timeout_s=1e9, detail=lambda: "every vehicle in TAKEOFF"))
        steps.append(_Step("arm", lambda now: self._armed(ln), lambda now: ln.command(MAV_CMD_COMPONENT_ARM_DISARM, 1),
                           timeout_s=15.0, detail=lambda: "armed"))
        steps.append(_Step("climb", lambda now: self._rel_alt(ln) >= alt - 5.0, timeout_s=120.0, retry_s=1e9,
                           detail=lambda: f"{self._rel_alt(ln):.1f} m above the ground (TKOFF_ALT {alt:g} m)"))
        steps.append(_Step("GUIDED", lambda now: self._mode_is(ln, ARDUPLANE_MODE_GUIDED), lambda now: self._guided(v),
                           timeout_s=10.0, detail=lambda: self._hold_text(v)))
        return steps

    def _steps_px4(self, v) -> list:
        ln = v.link
        alt = round(v.alt, 2)

        def ready(now):
            s, g = ln.latest.get("SYS_STATUS"), ln.latest.get("GPS_RAW_INT")
            return s is not None and g is not None and bool(s[1].onboard_control_sensors_health & PREARM_BIT) and g[1].fix_type >= 3

        state = {}

        def takeoff_begin(now):
            state.setdefault("amsl", self.homes[v.inst.index][2] + alt)
            ln.command(MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), float("nan"), float("nan"), state["amsl"])

        def loiter_done(now):
            return self._mode_is(ln, (PX4_MAIN_AUTO, PX4_SUB_LOITER)) and self._rel_alt(ln) >= alt - 5.0

        def stream_done(now):
            return v.hold is not None and v.last_hold_t is not None and v.hold_t0 is not None and v.last_hold_t - v.hold_t0 >= 1.5

        steps = self._steps_common(v)
        steps.append(_Step("ready", ready, timeout_s=60.0, retry_s=1e9, detail=lambda: "pre-arm checks passed, 3-D GPS fix"))
        steps += self._signing_steps(v)
        read = ("FW_AIRSPD_MIN", "FW_AIRSPD_TRIM", "FW_AIRSPD_MAX", "FW_THR_TRIM", "FW_R_LIM", "FW_P_LIM_MIN", "FW_P_LIM_MAX",
                "COM_OF_LOSS_T")
        steps += self._param_steps(v, read, ())
        steps.append(_Step("limits", lambda now: True, lambda now: self._apply_limits(v), timeout_s=5.0, detail=lambda: self._limits_text(v)))
        steps.append(_Step("ready to arm (all)", lambda now: True, barrier=True, timeout_s=1e9, detail=lambda: "every vehicle ready"))
        steps.append(_Step("arm", lambda now: self._armed(ln), lambda now: ln.command(MAV_CMD_COMPONENT_ARM_DISARM, 1),
                           timeout_s=15.0, detail=lambda: "armed"))
        steps.append(_Step("NAV_TAKEOFF", lambda now: self._mode_is(ln, (PX4_MAIN_AUTO, PX4_SUB_TAKEOFF)) or loiter_done(now),
                           takeoff_begin, timeout_s=10.0, detail=lambda: f"to {state.get('amsl', 0):.1f} m AMSL"))
        steps.append(_Step("loiter", loiter_done, timeout_s=120.0, retry_s=1e9,
                           detail=lambda: f"AUTO.LOITER at {self._rel_alt(ln):.1f} m above the ground"))
        steps.append(_Step("stream", stream_done, lambda now: self._start_hold(v, now), timeout_s=10.0, retry_s=1e9,
                           detail=lambda: "hold setpoints for 1.5 s"))
        steps.append(_Step("OFFBOARD", lambda now: self._mode_is(ln, PX4_MAIN_MODE_OFFBOARD),
                           lambda now: ln.command(MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MAIN_MODE_OFFBOARD),
                           timeout_s=10.0, detail=lambda: self._hold_text(v)))
        return steps

    def _apply_limits(self, v) -> None:
        ln, p = v.link, {k: val for k, (_, val) in v.link.params.items()}
        ln.throttle = ThrottleLoop(throttle_data(self.autopilot, p))
        if self.autopilot == "ardupilot":
            bank = math.radians(min(p.get("ROLL_LIMIT_DEG", 45.0), 45.0))
            pitch = (math.radians(p.get("PTCH_LIM_MIN_DEG", -20.0)), math.radians(p.get("PTCH_LIM_MAX_DEG", 25.0)))
            ln.speed_limits = (p.get("AIRSPEED_MIN", 0.0), p.get("AIRSPEED_MAX", math.inf))
        else:
            bank = math.radians(min(p.get("FW_R_LIM", 45.0), 45.0))
            pitch = (math.radians(p.get("FW_P_LIM_MIN", -30.0)), math.radians(p.get("FW_P_LIM_MAX", 30.0)))
            ln.speed_limits = (p.get("FW_AIRSPD_MIN", 0.0), p.get("FW_AIRSPD_MAX", math.inf))
        ln.att = AttitudeTargets(bank, pitch)

    def _limits_text(self, v) -> str:
        ln = v.link
        return (f"bank <= {math.degrees(ln.att.max_bank):.0f} deg, pitch {math.degrees(ln.att.pitch_min):.0f}.."
                f"{math.degrees(ln.att.pitch_max):.0f} deg, speed commands {ln.speed_limits[0]:g}..{ln.speed_limits[1]:g} m/s")

    def _hold_text(self, v) -> str:
        return f"holding course {math.degrees(v.course) % 360:.0f} deg, {v.alt:.0f} m, {v.speed:.1f} m/s"

    def _start_hold(self, v, now) -> None:
        if v.hold is None:
            v.hold = _Hold(v)
            v.hold_t0 = v.vtime(now)
            v.next_sp = v.hold_t0
            if v.link.mask & 0x40:
                v.link.command(MAV_CMD_DO_CHANGE_SPEED, 0, min(max(v.speed, v.link.speed_limits[0]), v.link.speed_limits[1]), -1, 0)

    def _guided(self, v) -> None:
        now = time.monotonic()
        self._start_hold(v, now)
        v.link.command(MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ARDUPLANE_MODE_GUIDED)

    # ------------------------------------------------------------ the loop
    def _service(self, v, now) -> None:
        """Heartbeats (1 Hz of the vehicle's time) and hold setpoints (HOLD_RATE_HZ) for one vehicle."""
        t = v.vtime(now)
        if v.next_hb is None or t >= v.next_hb or (now - getattr(v, "hb_wall", 0.0)) > 1.0:
            v.link.heartbeat()
            v.next_hb = t + 1.0
            v.hb_wall = now
        if v.hold is not None and ("GLOBAL_POSITION_INT" in v.link.latest and "ATTITUDE_QUATERNION" in v.link.latest):
            if t + 1e-9 >= v.next_sp:
                dt = 1.0 / HOLD_RATE_HZ if v.last_hold_t is None else max(t - v.last_hold_t, 1e-3)
                roll, pitch, thrust, err = v.hold.targets(dt)
                yaw = 0.0
                if v.link.yaw_in_q == "heading":
                    att = v.link.latest["ATTITUDE_QUATERNION"][1]
                    from fwformation.geometry.frames import R_to_euler

                    yaw = float(R_to_euler(quat_to_R((att.q1, att.q2, att.q3, att.q4)))[2])
                mask = v.link.mask if v.link.form != "rates" else 0x07
                v.link.send_attitude(t, euler_to_quat(roll, pitch, yaw), thrust, mask)
                v.last_hold_t = t
                v.next_sp = max(v.next_sp + 1.0 / HOLD_RATE_HZ, t)
                ok = abs(err[0]) < 5.0 and abs(err[1]) < math.radians(8.0) and abs(err[2]) < 1.5 and abs(err[3]) < math.radians(10.0)
                if ok and v.hold.started:
                    if v.hold.settled_since is None:
                        v.hold.settled_since = t
                else:
                    v.hold.settled_since = None
                v.hold.err = err

    def take_over(self) -> None:
        """Take every vehicle from boot to the hold, report each step; returns at the hand-over. SitlFault on failure."""
        self.vehicles = []
        for inst in self.instances:
            v = _Vehicle(self, inst, self.course[inst.index], self.alts[inst.index], self.speeds[inst.index])
            v.link = inst.link
            v.wall0 = time.monotonic()
            self.vehicles.append(v)
        for v in self.vehicles:
            v.steps = self._steps_ardupilot(v) if self.autopilot == "ardupilot" else self._steps_px4(v)
            v.steps.append(_Step("hold", lambda now, v=v: self._settled(v, now), lambda now, v=v: setattr(v.hold, "started", True),
                                 timeout_s=90.0, retry_s=1e9,
                                 detail=lambda v=v: "within 5 m, 8 deg, 1.5 m/s of its slot's altitude, course and speed for 3 s"))
            v.steps.append(_Step("hand-over (all)", lambda now: True, barrier=True, timeout_s=1e9, detail=lambda: "formation starts"))
        while True:
            now = time.monotonic()
            for v in self.vehicles:
                v.link.poll(now)
            for v in self.vehicles:
                self._check_alive(v, now)
                self._service(v, now)
                self._advance(v, now)
            if all(v.k >= len(v.steps) for v in self.vehicles):
                break
            self._wait_any(0.005)
        self.handover_wall = time.monotonic()

    def _check_alive(self, v, now) -> None:
        """SitlFault if v's process exited or it has been silent too long (wall time; 10 s before its clock is known)."""
        step = v.steps[min(v.k, len(v.steps) - 1)].name
        if not v.inst.alive():
            raise SitlFault(v.agent, step, f"the SITL process exited (code {v.inst.proc.poll()}); see {v.inst.log_path}")
        ln = v.link
        last = max(x for x in (v.wall0, ln.boot_wall, ln.peer_heartbeat_wall) if x is not None)
        limit = 10.0 if ln.boot_wall is None else max(self.silent_after_s / self.speedup, 1.0)
        if now - last > limit:
            raise SitlFault(v.agent, step, f"no telemetry for {now - last:.1f} s")

    def _settled(self, v, now) -> bool:
        h = v.hold
        return h is not None and h.settled_since is not None and v.vtime(now) - h.settled_since >= 3.0

    def _advance(self, v, now) -> None:
        """Run vehicle v's steps as far as they go now (every vehicle has the same list, barriers by index)."""
        while v.k < len(v.steps):
            st = v.steps[v.k]
            t = v.vtime(now)
            if st.barrier:
                j = v.k
                if not all(w.k >= j for w in self.vehicles):
                    return
                for w in self.vehicles:
                    if w.k == j:
                        w.k += 1
                        w.step_t0 = None
                self._say(f"all: {st.name}: {st.detail()}")
                self.log.append(("all", st.name, st.detail(), t))
                continue
            if v.step_t0 is None:
                v.step_t0, v.step_wall, v.next_begin = t, now, t
            if st.begin is not None and t >= v.next_begin:
                st.begin(now)
                v.next_begin = t + st.retry_s
            if st.done(now):
                detail = st.detail() if st.detail else "ok"
                self._say(f"{v.inst.name}: {st.name}: {detail} (t = {t:.1f} s)")
                self.log.append((v.agent, st.name, detail, t))
                v.k += 1
                v.step_t0 = None
                continue
            if t - v.step_t0 > st.timeout_s:
                extra = ""
                if st.name == "hold" and v.hold is not None and getattr(v.hold, "err", None) is not None:
                    e = v.hold.err
                    extra = (f" (altitude error {e[0]:.1f} m, course {math.degrees(e[1]):.1f} deg, speed {e[2]:.1f} m/s, "
                             f"roll {math.degrees(e[3]):.1f} deg)")
                texts = [tx for _, _, tx in v.link.texts[-3:]]
                raise SitlFault(v.agent, st.name, f"not done within {st.timeout_s:g} s of its time{extra}"
                                + (f"; it said: {' | '.join(texts)}" if texts else ""))
            return
