"""The closed loop over MAVLink: `fwformation vehicle` processes and `fwformation run --backend mavlink`.

One run (a module fixture, about 30 s of wall time): three vehicle processes
on free loopback ports, the controller flying them on their clock for up to
40 s; the F2 vehicle ends itself at 26 s of its own time (``--duration``: its
heartbeat just stops, as a crash looks from the link; the SITL tests kill a
real autopilot with SIGKILL). The documented policy is checked: the run ends
as a fault naming F2 3 s later, exit 3, with every row up to then in the CSV.
The errors must have fallen before that, and the surviving vehicles exit
cleanly on SIGTERM. Two shorter tests talk to one vehicle directly with
pymavlink and check how it flies the px4 forms and the ardupilot attitude,
speed commands and mode gating.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402


from fwformation.geometry.frames import R_to_euler  # noqa: E402
from fwformation.io.mavlink import quat_to_R  # noqa: E402
from helpers import THREE, write  # noqa: E402

pytestmark = [pytest.mark.jsbsim, pytest.mark.network, pytest.mark.slow]

CMD = [sys.executable, "-m", "fwformation.cli"]
F2_DURATION_S = 26.0


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def stop(proc, sig=signal.SIGTERM, timeout=10.0):
    """End a process we started (by its own pid), bounded; returns its exit code."""
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        return proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.wait(5)


@pytest.fixture(scope="module")
def loop_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("loop")
    scn = write(tmp, THREE)
    ports = [free_udp_port() for _ in range(3)]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    vehicles = [subprocess.Popen(CMD + ["vehicle", "--url", f"udpin:127.0.0.1:{p}", "--sysid", str(k + 1), "--scenario", str(scn),
                                        "--agent", a] + (["--duration", str(F2_DURATION_S)] if a == "F2" else []),
                                 stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, env=env)
                for k, (p, a) in enumerate(zip(ports, ("L", "F1", "F2")))]
    out = tmp / "o"
    argv = CMD + ["run", str(scn), "--backend", "mavlink", "--duration", "40", "--out", str(out), "--no-plots",
                  "--mavlink-sysid", "1", "--mavlink-timeout", "15"]
    for p in ports:
        argv += ["--mavlink", f"udpout:127.0.0.1:{p}"]
    t0 = time.monotonic()
    run = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        stdout, stderr = run.communicate(timeout=150)
        killed_rc = vehicles[2].wait(10)
    finally:
        if run.poll() is None:
            stop(run)
        rcs = [stop(v) for v in vehicles]
    logs = [v.stderr.read() for v in vehicles]
    with open(out / "mavlink.csv") as fh:
        rows = list(csv.DictReader(fh))
    return {"code": run.returncode, "stdout": stdout, "stderr": stderr, "rows": rows, "out": out,
            "summary": json.loads((out / "summary.json").read_text()), "vehicle_rcs": rcs[:2], "killed_rc": killed_rc,
            "vehicle_logs": logs, "wall_s": time.monotonic() - t0}


def _errors(rows, agent):
    t = np.array([float(r["t"]) for r in rows if r["agent"] == agent])
    e = np.array([float(r["pos_err_m"]) for r in rows if r["agent"] == agent])
    return t, e


def test_closed_loop_errors_fall(loop_run):
    rows = loop_run["rows"]
    t_end = float(rows[-1]["t"])
    assert t_end > 14.0, loop_run["stderr"]
    for agent in ("F1", "F2"):
        t, e = _errors(rows, agent)
        late = e[(t > t_end - 7.0) & (t < t_end - 3.5)]  # before F2 was lost
        late_rms = float(np.sqrt(np.mean(late**2)))
        # px4's attitude form on the emulated PX4 (attitude targets flown on our path loop): decimetres (late RMS
        # 0.25-1.02 m, max 0.41-1.48 m in 11 runs here, some beside a CPU burner; 1.53 m on CI), not the centimetres of the
        # rates form on the path loop. The vehicles fly on their own until the run starts, so the error at its
        # start varies (2.8-14 m); the fall is judged by the late window's RMS against the run's largest, since its
        # max against a start of under 3 m is within the swing (CI: 1.53 against 2.92)
        assert late_rms < 0.5 * e.max() and late_rms < 1.2 and late.max() < 2.0, (agent, e.max(), late_rms, late.max())
    t, e = _errors(rows, "L")
    # the root on its (anchored) reference: it starts level under a climbing reference, the gap closes slowly
    late = e[(t > t_end - 7.0) & (t < t_end - 3.5)].max()
    assert late < 3.0 and late < 0.7 * e.max(), (e.max(), late)
    s = loop_run["summary"]["mavlink"]
    assert [ln["system_id"] for ln in s["links"]] == [1, 2, 3] and s["profile"] == "px4"
    assert abs(s["anchor"]["rotation_deg"]) < 5.0
    # the telemetry was fresh: position messages at 25 Hz, extrapolated at most 0.2 s
    ages = np.array([float(r["telemetry_age_s"]) for r in rows if float(r["t"]) < t_end - 4.0])
    assert np.percentile(ages, 99) < 0.1


def test_a_lost_vehicle_ends_the_run_as_a_fault_with_the_rows_kept(loop_run):
    r = loop_run
    assert r["code"] == 3, r["stderr"]
    assert r["killed_rc"] == 0 and "stopped at t = 26.00 s" in r["vehicle_logs"][2]
    err = r["stderr"]
    assert "fault: mavlink run ended at t = " in err and "vehicle lost: no HEARTBEAT for 3." in err and "(F2)" in err, err
    f = r["summary"]["backends"]["mavlink"]["fault"]
    assert f["agent"] == "F2" and "system id 3" in f["message"]
    lost = r["summary"]["mavlink"]["lost"]
    assert lost["agent"] == "F2" and lost["system_id"] == 3 and 3.0 <= lost["silent_s"] < 3.5
    # the run's clock is the vehicles': F2 ended at 26 s of its own, which started before the run's t = 0 (the run
    # starts up first) and the others' clocks ran on for the 3 s of silence
    assert F2_DURATION_S - 12.0 < f["t_s"] < F2_DURATION_S + 3.5, f
    assert len(r["rows"]) == 3 * (round(f["t_s"] / 0.02))
    assert r["summary"]["mavlink"]["clock"] == "vehicle" and r["summary"]["mavlink"]["clock_lag_max_s"] < 1.0
    assert r["wall_s"] < 150  # a hang guard, not a speed test


def test_surviving_vehicles_exit_cleanly_on_sigterm(loop_run):
    # stopped by SIGTERM: the exit code every fwformation command has for it (docs/cli.md)
    assert loop_run["vehicle_rcs"] == [143, 143], loop_run["vehicle_logs"]
    for log in loop_run["vehicle_logs"][:2]:
        assert "stopped by SIGTERM at t = " in log and "setpoints" in log


class OneVehicle:
    """One `fwformation vehicle` on a free port and a pymavlink peer that streams to it and records what comes back."""

    def __init__(self, *extra):
        self.port = free_udp_port()
        self.proc = subprocess.Popen(CMD + ["vehicle", "--url", f"udpin:127.0.0.1:{self.port}", "--sysid", "9", "--airspeed", "22",
                                            *extra], stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
        self.c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{self.port}", source_system=9, source_component=191)
        self.got = {"pos": [], "hud": [], "ack": [], "hb": [], "att": [], "nav": [], "servo": []}
        deadline = time.monotonic() + 20
        while not self.got["hb"] and time.monotonic() < deadline:  # wait for it to start
            self.c.mav.heartbeat_send(18, 8, 0, 0, 4)
            m = self.c.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if m:
                self.got["hb"].append(m)
        assert self.got["hb"] and self.got["hb"][0].type == 1 and self.got["hb"][0].get_srcSystem() == 9  # MAV_TYPE_FIXED_WING

    KEYS = {"LOCAL_POSITION_NED": "pos", "VFR_HUD": "hud", "COMMAND_ACK": "ack", "HEARTBEAT": "hb", "ATTITUDE_QUATERNION": "att",
            "NAV_CONTROLLER_OUTPUT": "nav", "SERVO_OUTPUT_RAW": "servo"}

    def fly(self, seconds, send):
        t_end = time.monotonic() + seconds
        k = 0
        while time.monotonic() < t_end:
            if send is not None:
                send(k)
            k += 1
            t_next = time.monotonic() + 0.02
            while time.monotonic() < t_next:
                m = self.c.recv_match(blocking=True, timeout=0.005)
                if m is not None and m.get_type() in self.KEYS:
                    self.got[self.KEYS[m.get_type()]].append((time.monotonic(), m))

    def after(self, key, t_from):
        return [m for w, m in self.got[key] if w >= t_from]

    def course_rate(self, t_from):
        pts = [(w, math.atan2(m.vy, m.vx)) for w, m in self.got["pos"] if w >= t_from]
        w = np.array([p[0] for p in pts])
        chi = np.unwrap([p[1] for p in pts])
        return np.polyfit(w, chi, 1)[0]

    def close(self):
        self.c.close()
        assert stop(self.proc) == 143  # stopped by SIGTERM (docs/cli.md)


def q_of(roll_deg, pitch_deg=0.0, yaw_deg=0.0):
    from fwformation.io.mavlink import euler_to_quat

    return list(euler_to_quat(math.radians(roll_deg), math.radians(pitch_deg), math.radians(yaw_deg)))


def test_px4_vehicle_flies_attitude_and_body_rates_and_drops_a_lost_stream():
    v = OneVehicle("--autopilot", "px4")
    try:
        # attitude + thrust (0x07): bank -20 deg, held with the thrust given; the yaw in q is ignored
        t1 = time.monotonic()
        v.fly(4.0, lambda k: v.c.mav.set_attitude_target_send(k * 20, 9, 1, 0x07, q_of(-20, 0, 120), 0, 0, 0, 0.6))
        assert v.course_rate(t1 + 2.0) == pytest.approx(-9.80665 * math.tan(math.radians(20)) / 22.0, rel=0.25)
        assert all(m.throttle == 60 for m in v.after("hud", t1 + 0.5))
        # body rates (0x80), flown on the rate loop: the measured roll rate follows p = 0.15 rad/s
        t2 = time.monotonic()
        v.fly(1.5, lambda k: v.c.mav.set_attitude_target_send(k * 20, 9, 1, 0x80, [1, 0, 0, 0], 0.15, 0.0, 0.0, 0.6))
        p = [m.rollspeed for m in v.after("att", t2 + 0.8)]
        assert p and np.mean(p) == pytest.approx(0.15, abs=0.05)
        # the stream stops: after COM_OF_LOSS_T (1 s) it holds wings level on its own speed loop
        t3 = time.monotonic()
        v.fly(4.0, None)
        roll = [R_to_euler(quat_to_R((m.q1, m.q2, m.q3, m.q4)))[0] for m in v.after("att", t3 + 3.0)]
        assert roll and abs(np.degrees(np.mean(roll))) < 5.0
    finally:
        v.close()


def test_ardupilot_vehicle_reads_the_mask_speed_commands_and_modes_as_arduplane():
    v = OneVehicle("--autopilot", "ardupilot")
    try:
        # 0x47: roll, pitch and yaw from q, throttle ignored; DO_CHANGE_SPEED 25 accepted, 35 refused (AIRSPEED_MAX 30)
        v.c.mav.command_long_send(9, 1, 178, 0, 0, 25.0, -1, 0, 0, 0, 0)
        v.c.mav.command_long_send(9, 1, 178, 0, 0, 35.0, -1, 0, 0, 0, 0)
        t1 = time.monotonic()
        v.fly(4.0, lambda k: v.c.mav.set_attitude_target_send(k * 20, 9, 1, 0x47, q_of(-20, 2, 0), 0, 0, 0, 0.05))
        assert [a.result for a in v.after("ack", t1 - 1) if a.command == 178] == [0, 4]
        nav = v.after("nav", t1 + 0.5)
        assert nav and all(abs(m.nav_roll + 20) < 0.01 and abs(m.nav_pitch - 2) < 0.01 for m in nav)
        assert all(m.servo4_raw == 1500 for m in v.after("servo", t1 + 0.5))  # yaw 0: a neutral rudder
        air = [m.airspeed for m in v.after("hud", t1 + 3.0)]
        assert v.course_rate(t1 + 2.0) == pytest.approx(-9.80665 * math.tan(math.radians(20)) / np.mean(air), rel=0.25)
        assert len({m.throttle for m in v.after("hud", t1 + 0.5)}) > 3  # its own speed loop, not the thrust field (5 %)
        t1b = time.monotonic()
        v.fly(0.6, lambda k: v.c.mav.set_attitude_target_send(k * 20, 9, 1, 0x47, q_of(0, 40, 0), 0, 0, 0, 0.9))
        assert all(abs(m.nav_pitch - 25) < 0.01 for m in v.after("nav", t1b + 0.3))  # PTCH_LIM_MAX_DEG 25
        # 0x84: roll and pitch only (yaw free), thrust applied; a yaw of 30 deg is then not a rudder command
        t2 = time.monotonic()
        v.fly(2.0, lambda k: v.c.mav.set_attitude_target_send(k * 20, 9, 1, 0x84, q_of(10, 2, 30), 0, 0, 0, 0.45))
        assert all(m.throttle == 45 for m in v.after("hud", t2 + 0.5))
        assert all(m.servo4_raw == 1500 for m in v.after("servo", t2 + 0.5))
        # 0x07: every angle, yaw 30 deg = 3000 cd of the 4500 rudder range: servo4 1500 + 400 * 3000 / 4500 (1100..1900 us)
        t3 = time.monotonic()
        v.fly(1.0, lambda k: v.c.mav.set_attitude_target_send(k * 20, 9, 1, 0x07, q_of(0, 2, 30), 0, 0, 0, 0.45))
        assert {m.servo4_raw for m in v.after("servo", t3 + 0.3)} == {1767}
        # out of GUIDED (LOITER, 12): setpoints are ignored, the targets time out; back in GUIDED they count again
        v.c.mav.command_long_send(9, 1, 176, 0, 1, 12, 0, 0, 0, 0, 0)
        t4 = time.monotonic()
        v.fly(1.5, lambda k: v.c.mav.set_attitude_target_send(k * 20, 9, 1, 0x84, q_of(25, 0, 0), 0, 0, 0, 0.45))
        assert v.got["hb"][-1][1].custom_mode == 12
        assert all(m.nav_roll == 0 for m in v.after("nav", t4 + 0.3))
        # a DO_SET_MODE that names no mode (NaN, 2^40, 2.5) is denied and the vehicle flies on in its mode
        t5 = time.monotonic()
        for bad in (float("nan"), 2.0**40, 2.5):
            v.c.mav.command_long_send(9, 1, 176, 0, 1, bad, 0, 0, 0, 0, 0)
        v.fly(1.0, None)
        assert [a.result for a in v.after("ack", t5) if a.command == 176] == [2, 2, 2]
        beats = [x[1] for x in v.got["hb"] if isinstance(x, tuple) and x[0] >= t5]  # (the first is the bare start one)
        assert beats and all(m.custom_mode == 12 for m in beats)
    finally:
        v.close()
