"""MAVLink output (`fwformation run --mavlink`): fields, rates, heartbeats, ids, profiles, takeover, errors.

Everything is on loopback, on ports the kernel picks (bind to port 0), and
every wait is bounded. The decoder is pymavlink's (a `udpin` listener in the
test); `test_mavsdk_decodes_the_same_setpoints` decodes the same stream a
second time with MAVSDK's own C++ parser (the `mavsdk` wheel, >= 4: libcmavsdk
in-process through ctypes, its MavlinkDirect plugin; no mavsdk_server
binary), and is skipped where that wheel is not installed (`pip install
".[test,mavsdk]"`). MAVSDK delivers only messages addressed to its own
system id (or to all), so there it is configured as the vehicle's autopilot
(system 5, component 1).
"""

from __future__ import annotations

import csv
import json
import math
import os
import socket
import threading
import time

import numpy as np
import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from fwformation import cli  # noqa: E402
from fwformation.geometry.frames import R_to_euler, euler_to_R  # noqa: E402
from fwformation.io.mavlink import (  # noqa: E402
    MavlinkError, euler_to_quat, link_urls, parse_sysids, parse_url, quat_to_R, time_boot_ms)

from helpers import SMALL, write  # noqa: E402

pytestmark = pytest.mark.network

f32 = lambda x: float(np.float32(x))  # noqa: E731


def same_f32(decoded, csv_text):
    """A decoded float32 equals the CSV's number rounded to float32 (one float32 ulp: the CSV has 9 digits)."""
    want = np.float32(float(csv_text))
    return abs(float(decoded) - float(want)) <= float(np.spacing(abs(want)))


class Listener:
    """A pymavlink udpin socket on a free loopback port, drained into a list with arrival times."""

    def __init__(self):
        self.conn = mavutil.mavlink_connection("udpin:127.0.0.1:0")
        # A run without --realtime sends hundreds of datagrams per link in a fraction of a second while this
        # thread shares the GIL with it; the default buffer (~200 datagrams) then drops some. Ask for 4 MiB
        # (SO_RCVBUFFORCE where we may, else SO_RCVBUF capped at net.core.rmem_max) so the count checks below
        # test the sender, not this socket.
        try:
            self.conn.port.setsockopt(socket.SOL_SOCKET, getattr(socket, "SO_RCVBUFFORCE", 33), 1 << 22)
        except OSError:
            self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.port = self.conn.port.getsockname()[1]
        self.url = f"udpout:127.0.0.1:{self.port}"
        self.msgs = []

    def drain(self):
        while True:
            m = self.conn.recv_match(blocking=False)
            if m is None:
                return
            if m.get_type() != "BAD_DATA":
                self.msgs.append((time.monotonic(), m))

    def of(self, mtype):
        return [(w, m) for w, m in self.msgs if m.get_type() == mtype]

    def close(self):
        self.conn.close()


def run_threaded(argv, listeners, timeout=40.0, while_running=None):
    """cli.main in a thread while the listeners drain; returns the exit code (bounded by timeout)."""
    res = {}
    th = threading.Thread(target=lambda: res.setdefault("code", cli.main([str(a) for a in argv])), daemon=True)
    th.start()
    t_end = time.monotonic() + timeout
    while th.is_alive() and time.monotonic() < t_end:
        for ls in listeners:
            ls.drain()
        if while_running:
            while_running()
        time.sleep(0.001)
    th.join(0.1)
    assert not th.is_alive(), "the run did not end in time"
    time.sleep(0.05)
    for ls in listeners:
        ls.drain()
    return res["code"]


def read_csv(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


@pytest.fixture
def listeners():
    ls = [Listener() for _ in range(3)]
    yield ls
    for x in ls:
        x.close()


# ------------------------------------------------------------------ pure functions
def test_urls_defaults_stride_and_refusals():
    assert [str(u) for u in link_urls([], 3, "px4")] == [f"udpin:127.0.0.1:{14540 + i}" for i in range(3)]
    assert [str(u) for u in link_urls([], 2, "ardupilot")] == ["udpin:127.0.0.1:14550", "udpin:127.0.0.1:14560"]
    assert [str(u) for u in link_urls(["udpout:127.0.0.1:14600"], 3, "px4", 10)] == [
        "udpout:127.0.0.1:14600", "udpout:127.0.0.1:14610", "udpout:127.0.0.1:14620"]
    assert str(parse_url("udp:127.0.0.1:5")) == "udpin:127.0.0.1:5"
    for bad, why in [("udpbcast:255.255.255.255:14550", "broadcast"), ("udpout:255.255.255.255:1", "broadcast"),
                     ("udpout:224.0.0.1:14550", "multicast"), ("serial:/dev/ttyS0:57600", "unknown scheme"),
                     ("udpout:127.0.0.1", "not a link URL"), ("udpout:127.0.0.1:99999", "outside"),
                     ("udpout:127.0.0.1:x", "not a number"), ("udpout:0.0.0.0:14550", "cannot send")]:
        with pytest.raises(MavlinkError, match=why):
            parse_url(bad)
    with pytest.raises(MavlinkError, match="2 URL"):
        link_urls(["udpout:127.0.0.1:1", "udpout:127.0.0.1:2"], 3, "px4")
    with pytest.raises(MavlinkError, match="share the link"):
        link_urls(["udpout:127.0.0.1:1", "udpout:127.0.0.1:1"], 2, "px4")
    assert parse_sysids("4", 3) == [4, 5, 6] and parse_sysids("9,3,7", 3) == [9, 3, 7] and parse_sysids(None, 3) is None
    for bad in ("0", "1,2", "a", "255", "3,3,4"):
        with pytest.raises(MavlinkError):
            parse_sysids(bad, 3)


def test_quaternions_and_time_boot_ms():
    rng = np.random.default_rng(1)
    for _ in range(50):
        e = rng.uniform([-3, -1.5, -3], [3, 1.5, 3])
        q = euler_to_quat(*e)
        assert np.linalg.norm(q) == pytest.approx(1.0)
        assert quat_to_R(q) == pytest.approx(euler_to_R(*e), abs=1e-12)
    assert time_boot_ms(1.2345) == 1234 or time_boot_ms(1.2345) == 1235
    assert time_boot_ms(2**32 / 1000 + 0.5) == 500


# ------------------------------------------------------------------ px4 profile
def test_px4_rate_setpoints_equal_the_csv_commands(tmp_path, capsys, listeners):
    out = tmp_path / "o"
    argv = ["run", write(tmp_path, SMALL), "--out", out, "--no-plots", "--mavlink-sysid", "7,3,12", "--mavlink-setpoint", "rates"]
    for ls in listeners:
        argv += ["--mavlink", ls.url]
    code = run_threaded(argv, listeners)
    err = capsys.readouterr().err
    assert code == 0, err
    rows = read_csv(out / "kinematic.csv")
    sent = read_csv(out / "setpoints.csv")
    s = json.loads((out / "summary.json").read_text())
    assert [ln["system_id"] for ln in s["mavlink"]["links"]] == [7, 3, 12]
    for ls, agent, sysid in zip(listeners, ("L", "F1", "F2"), (7, 3, 12)):
        sats = [m for _, m in ls.of("SET_ATTITUDE_TARGET")]
        want = [r for r in rows if r["agent"] == agent]
        assert len(sats) == len(want) == 101  # 50 Hz = every step of dt 0.02 over 2 s, t = 0 included
        thrust = {int(r["time_boot_ms"]): r["thrust"] for r in sent if r["agent"] == agent}
        for m, r in zip(sats, want):
            assert m.get_srcSystem() == sysid and m.get_srcComponent() == 191
            assert m.target_system == sysid and m.target_component == 1
            assert m.type_mask == 0x80
            assert m.time_boot_ms == round(float(r["t"]) * 1000)
            assert same_f32(m.body_roll_rate, r["cmd_wx"]) and same_f32(m.body_pitch_rate, r["cmd_wy"])
            assert same_f32(m.body_yaw_rate, r["cmd_wz"])
            assert same_f32(m.thrust, thrust[m.time_boot_ms]) and 0.0 <= m.thrust <= 1.0
        hbs = [m for _, m in ls.of("HEARTBEAT")]
        assert hbs and all(m.type == 18 and m.autopilot == 8 and m.get_srcSystem() == sysid for m in hbs)


@pytest.mark.parametrize("rate", [50, 25])
def test_realtime_rate_and_one_heartbeat_a_second(tmp_path, capsys, listeners, rate):
    out = tmp_path / "o"
    argv = ["run", write(tmp_path, SMALL), "--out", out, "--no-plots", "--duration", "3", "--realtime",
            "--mavlink-rate", str(rate), "--mavlink-sysid", "2"]
    for ls in listeners:
        argv += ["--mavlink", ls.url]
    t0 = time.monotonic()
    code = run_threaded(argv, listeners)
    assert code == 0, capsys.readouterr().err
    assert time.monotonic() - t0 >= 3.0  # paced to the wall clock
    for k, ls in enumerate(listeners):
        sats = ls.of("SET_ATTITUDE_TARGET")
        assert {m.get_srcSystem() for _, m in sats} == {2 + k}
        wall = np.array([w for w, _ in sats])
        measured = (len(wall) - 1) / (wall[-1] - wall[0])
        assert measured == pytest.approx(rate, rel=0.10), measured
        assert len(sats) == pytest.approx(3 * rate + 1, abs=1)  # t = 0, 1/rate, ..., 3.0
        hb = np.array([w for w, _ in ls.of("HEARTBEAT")])
        assert len(hb) == 4  # t = 0, 1, 2, 3
        assert np.diff(hb) == pytest.approx([1.0, 1.0, 1.0], abs=0.1)


def test_px4_default_is_attitude_and_thrust(tmp_path, capsys, listeners):
    """The px4 default: type_mask 0x07, q = (coordinated-turn bank, pitch target, present heading), thrust from our loop."""
    out = tmp_path / "o"
    argv = ["run", write(tmp_path, SMALL), "--out", out, "--no-plots", "--duration", "6", "--mavlink-sysid", "1"]
    for ls in listeners:
        argv += ["--mavlink", ls.url]
    assert run_threaded(argv, listeners) == 0, capsys.readouterr().err
    rows = read_csv(out / "kinematic.csv")
    sent = read_csv(out / "setpoints.csv")
    for ls, agent in zip(listeners, ("L", "F1", "F2")):
        sats = [m for _, m in ls.of("SET_ATTITUDE_TARGET")]
        assert len(sats) == 301 and {m.type_mask for m in sats} == {0x07}
        mine = [r for r in rows if r["agent"] == agent]
        thrust = {int(r["time_boot_ms"]): r["thrust"] for r in sent if r["agent"] == agent}
        for m, r in zip(sats, mine):
            assert (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate) == (0.0, 0.0, 0.0)
            assert R_to_euler(quat_to_R(m.q))[2] == pytest.approx(float(r["yaw"]), abs=1e-5)  # PX4 reads yaw as yaw
            assert 0.0 <= m.thrust <= 1.0 and same_f32(m.thrust, thrust[m.time_boot_ms])
    lead = [m for _, m in listeners[0].of("SET_ATTITUDE_TARGET")][-50:]
    bank = np.degrees([R_to_euler(quat_to_R(m.q))[0] for m in lead])
    assert np.all((bank > 9.0) & (bank < 14.0)), bank  # atan(20 * 0.1 / g) = 11.5 deg for the leader's 0.1 rad/s turn


# ------------------------------------------------------------------ ardupilot profile
def test_ardupilot_profile_roll_pitch_and_thrust_yaw_left_to_arduplane(tmp_path, capsys, listeners):
    """0x84: ArduPlane takes roll and pitch from q (attitude + yaw-rate bits set), the yaw stays with its yaw controller."""
    out = tmp_path / "o"
    argv = ["run", write(tmp_path, SMALL), "--out", out, "--no-plots", "--duration", "8", "--autopilot", "ardupilot",
            "--mavlink-sysid", "1"]
    for ls in listeners:
        argv += ["--mavlink", ls.url]
    code = run_threaded(argv, listeners)
    assert code == 0, capsys.readouterr().err
    for ls in listeners:
        sats = [m for _, m in ls.of("SET_ATTITUDE_TARGET")]
        assert len(sats) == 401 and {m.type_mask for m in sats} == {0x84}
        for m in sats:
            assert sum(c * c for c in m.q) == pytest.approx(1.0, abs=1e-6)
            assert R_to_euler(quat_to_R(m.q))[2] == pytest.approx(0.0, abs=1e-6)  # a zero yaw: a neutral rudder if read
            assert (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate) == (0.0, 0.0, 0.0) and 0.0 <= m.thrust <= 1.0
        assert not ls.of("COMMAND_LONG")  # our thrust flies the speed: no DO_CHANGE_SPEED
    lead = [m for _, m in listeners[0].of("SET_ATTITUDE_TARGET")][-50:]
    bank = np.degrees([R_to_euler(quat_to_R(m.q))[0] for m in lead])
    assert np.all((bank > 9.0) & (bank < 14.0)), bank


def test_ardupilot_tecs_form_masks_thrust_and_sends_speed_commands(tmp_path, capsys, listeners):
    out = tmp_path / "o"
    argv = ["run", write(tmp_path, SMALL), "--out", out, "--no-plots", "--duration", "8", "--autopilot", "ardupilot",
            "--mavlink-setpoint", "attitude-tecs", "--mavlink-sysid", "1"]
    for ls in listeners:
        argv += ["--mavlink", ls.url]
    code = run_threaded(argv, listeners)
    assert code == 0, capsys.readouterr().err
    rows = read_csv(out / "kinematic.csv")
    for ls, agent in zip(listeners, ("L", "F1", "F2")):
        sats = [m for _, m in ls.of("SET_ATTITUDE_TARGET")]
        assert len(sats) == 401
        assert {m.type_mask for m in sats} == {0x47}  # never 0x80 in this profile
        for m in sats:
            assert sum(c * c for c in m.q) == pytest.approx(1.0, abs=1e-6)
            assert (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate, m.thrust) == (0.0, 0.0, 0.0, 0.0)
            # ArduPlane flies this yaw as a rudder command (0x47 leaves the yaw in): zero, not the heading
            assert R_to_euler(quat_to_R(m.q))[2] == pytest.approx(0.0, abs=1e-6)
        mine = [r for r in rows if r["agent"] == agent]
        cmds = [m for _, m in ls.of("COMMAND_LONG")]
        assert cmds and {m.command for m in cmds} == {178}
        for m in cmds:
            assert m.param1 == 0 and m.param3 == -1 and m.target_system == ls.msgs[0][1].get_srcSystem()
        sent = [r for r in read_csv(out / "setpoints.csv") if r["agent"] == agent and r["speed_cmd"] != "nan"]
        assert len(sent) == len(cmds) and all(same_f32(m.param2, r["speed_cmd"]) for r, m in zip(sent, cmds))
        ts = np.array([float(r["t"]) for r in sent])
        vs = np.array([float(r["speed_cmd"]) for r in sent])
        assert ts[0] == 0.0 and np.all(np.diff(ts) >= 0.5 - 1e-9)  # at most 2 Hz
        assert np.all((np.abs(np.diff(vs)) > 0.2) | (np.diff(ts) >= 5.0 - 1e-9))  # only on a change (or the 5 s refresh)
        v_csv = {round(float(r["t"]), 3): float(r["cmd_v"]) for r in mine}
        assert all(v == pytest.approx(v_csv[round(t, 3)], abs=1e-6) for t, v in zip(ts, vs))


def test_setpoint_forms_each_profile_refuses(tmp_path, capsys):
    for prof, form, why in (("ardupilot", "rates", "ignores the body-rate fields"), ("px4", "attitude-tecs", "no offboard attitude form")):
        code = cli.main([str(a) for a in ["run", write(tmp_path, SMALL), "--out", tmp_path / "o", "--no-plots", "--mavlink",
                                          "udpout:127.0.0.1:9", "--mavlink-stride", "1", "--autopilot", prof, "--mavlink-setpoint", form]])
        err = capsys.readouterr().err
        assert code == 2 and why in err and err.count("\n") == 1, err


# ------------------------------------------------------------------ ids, takeover, a silent peer
class FakeAutopilot:
    """A pymavlink peer on a free port that answers with an autopilot HEARTBEAT (PX4, armed, not offboard)."""

    def __init__(self, sysid, custom_mode=(4 << 16)):
        self.ls = Listener()
        self.sysid = sysid
        self.custom_mode = custom_mode
        self.ls.conn.mav.srcSystem = sysid
        self.ls.conn.mav.srcComponent = 1
        self.next = 0.0

    def tick(self):
        now = time.monotonic()
        if self.ls.msgs and now >= self.next:  # once it has heard us, like PX4 on its offboard link
            self.ls.conn.mav.heartbeat_send(1, 12, 128 | 1, self.custom_mode, 4)
            self.next = now + 0.2
        for _, m in self.ls.msgs[-5:]:
            if m.get_type() == "COMMAND_LONG" and m.command == 176:
                self.custom_mode = int(m.param2) << 16


def test_sysid_adopted_from_the_heartbeat_and_takeover_after_one_second(tmp_path, capsys):
    peers = [FakeAutopilot(40 + k) for k in range(3)]
    out = tmp_path / "o"
    argv = ["run", write(tmp_path, SMALL), "--out", out, "--no-plots", "--realtime", "--mavlink-takeover"]
    for p in peers:
        argv += ["--mavlink", p.ls.url]
    code = run_threaded(argv, [p.ls for p in peers], while_running=lambda: [p.tick() for p in peers])
    assert code == 0, capsys.readouterr().err
    s = json.loads((out / "summary.json").read_text())
    assert [ln["system_id"] for ln in s["mavlink"]["links"]] == [40, 41, 42]
    for p in peers:
        sats = [(w, m) for w, m in p.ls.of("SET_ATTITUDE_TARGET")]
        assert {m.get_srcSystem() for _, m in sats} == {p.sysid} and {m.target_system for _, m in sats} == {p.sysid}
        modes = [(w, m) for w, m in p.ls.of("COMMAND_LONG") if m.command == 176]
        assert len(modes) == 1, "one request, confirmed by the heartbeat"
        w, m = modes[0]
        assert m.param1 == 1 and m.param2 == 6  # custom mode enabled, PX4 OFFBOARD
        assert w - sats[0][0] >= 0.95  # after the stream has run for a second
        assert not [m for _, m in p.ls.of("COMMAND_LONG") if m.command == 400]  # armed already: no arming
        p.ls.close()


def test_no_takeover_without_the_flag_and_a_silent_peer_is_a_warning(tmp_path, capsys, caplog, listeners):
    out = tmp_path / "o"
    argv = ["run", write(tmp_path, SMALL), "--out", out, "--no-plots", "--duration", "1", "--mavlink-timeout", "1"]
    for ls in listeners:
        argv += ["--mavlink", ls.url]
    t0 = time.monotonic()
    code = run_threaded(argv, listeners)
    err = capsys.readouterr().err
    assert code == 0, err
    assert time.monotonic() - t0 < 10
    assert "no autopilot HEARTBEAT within 1 s; using system id 1" in err + caplog.text  # a warning on stderr
    for k, ls in enumerate(listeners):
        assert {m.get_srcSystem() for _, m in ls.msgs} == {k + 1}
        assert not ls.of("COMMAND_LONG")


# ------------------------------------------------------------------ bad input: one line, exit 2, bounded
@pytest.mark.parametrize("extra, msg", [
    (["--mavlink", "udpout:127.0.0.1"], "not a link URL"),
    (["--mavlink", "udpbcast:255.255.255.255:14550"], "broadcast"),
    (["--mavlink", "udpout:127.0.0.1:1", "--mavlink", "udpout:127.0.0.1:2"], "2 URL(s) for 3 vehicles"),
    (["--mavlink", "udpout:127.0.0.1:1", "--mavlink-stride", "0"], "--mavlink-stride: must be >= 1"),
    (["--mavlink", "udpout:no-such-host.invalid:1", "--mavlink-stride", "1"], "unknown host"),
    (["--mavlink", "--mavlink-rate", "100"], "above the control rate 1/dt = 50 Hz"),
    (["--mavlink", "--mavlink-takeover"], "--mavlink-takeover: needs --realtime"),
    (["--mavlink-sysid", "3"], "need --mavlink"),
    (["--backend", "both", "--mavlink"], "streams one run"),
])
def test_bad_mavlink_input_exits_2(tmp_path, capsys, extra, msg):
    text = SMALL + "backend: {fdm_hz: 100}\n"  # jsbsim-valid, for --backend both
    code = cli.main([str(a) for a in ["run", write(tmp_path, text), "--out", tmp_path / "o", "--no-plots", *extra]])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("error: ") and msg in err and err.count("\n") == 1, err


def test_busy_port_exits_2(tmp_path, capsys):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    try:
        port = s.getsockname()[1]
        code = cli.main([str(a) for a in ["run", write(tmp_path, SMALL), "--out", tmp_path / "o", "--no-plots",
                                          "--mavlink", f"udpin:127.0.0.1:{port}", "--mavlink-stride", "1"]])
    finally:
        s.close()
    err = capsys.readouterr().err
    assert code == 2 and f"error: udpin:127.0.0.1:{port}: UDP port {port} is already in use" in err, err


def test_backend_mavlink_without_vehicles_exits_2_in_bounded_time(tmp_path, capsys, listeners):
    argv = ["run", write(tmp_path, SMALL), "--out", tmp_path / "o", "--no-plots", "--backend", "mavlink",
            "--mavlink-timeout", "1.5"]
    for ls in listeners:
        argv += ["--mavlink", ls.url]  # they listen but never answer
    t0 = time.monotonic()
    code = cli.main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert code == 2, err
    assert time.monotonic() - t0 < 8
    assert err.startswith(f"error: --mavlink {listeners[0].url} (L): no HEARTBEAT / LOCAL_POSITION_NED / ATTITUDE_QUATERNION "
                          "from the vehicle within 1.5 s (and 2 more vehicles)"), err
    for ls in listeners:  # it did try: our heartbeats reached them
        ls.drain()
        assert ls.of("HEARTBEAT")


def test_vehicle_bad_input_exits_2(capsys):
    for argv, msg in [(["vehicle", "--url", "udpbcast:255.255.255.255:1"], "broadcast"),
                      (["vehicle", "--url", "udpin:127.0.0.1:1", "--sysid", "300"], "--sysid: 300"),
                      (["vehicle", "--url", "udpin:127.0.0.1:1", "--position", "0,0,-2"], "above the ground"),
                      (["vehicle", "--url", "udpin:127.0.0.1:1", "--aircraft", "concorde9"], "unknown airframe"),
                      (["vehicle", "--url", "udpin:127.0.0.1:1", "--scenario", "paper_5_helix", "--agent", "Z"], "--agent")]:
        code = cli.main(argv)
        err = capsys.readouterr().err
        assert code == 2 and err.startswith("error: ") and msg in err, err


# ------------------------------------------------------------------ a second decoder: MAVSDK's own parser
def test_mavsdk_decodes_the_same_setpoints(tmp_path, capsys):
    mavsdk = pytest.importorskip("mavsdk", minversion="4")
    from mavsdk.plugins.mavlink_direct import MavlinkDirect

    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    # MAVSDK delivers only what is addressed to it (or to all): it plays the vehicle's autopilot, system 5 component 1
    cfg = mavsdk.Configuration.create_manual(5, 1, False)
    sdk = mavsdk.Mavsdk(cfg)
    got = []
    try:
        res = sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        assert res == mavsdk.ConnectionResult.SUCCESS, res
        out = tmp_path / "o"
        argv = ["run", write(tmp_path, SMALL.replace("duration: 2.0", "duration: 4.0")), "--out", out, "--no-plots",
                "--realtime", "--mavlink-sysid", "5", "--mavlink", f"udpout:127.0.0.1:{port}", "--mavlink-stride", "1000",
                "--mavlink-setpoint", "rates"]
        direct = {}

        def attach():
            if direct or not sdk.get_systems():
                return
            for system in sdk.get_systems():
                if system.get_system_id() == 5:
                    d = MavlinkDirect(system)
                    d.subscribe_message("SET_ATTITUDE_TARGET", lambda m, _ud: got.append(json.loads(m.fields_json)))
                    direct["d"] = d

        code = run_threaded(argv, [], while_running=attach)
        assert code == 0, capsys.readouterr().err
    finally:
        sdk.destroy()
    assert len(got) > 50, "MAVSDK saw the system and decoded its setpoints"
    rows = {round(float(r["t"]) * 1000): r for r in read_csv(out / "kinematic.csv") if r["agent"] == "L"}
    for f in got:
        r = rows[int(f["time_boot_ms"])]
        assert int(f["type_mask"]) == 0x80 and int(f["target_system"]) == 5
        assert same_f32(f["body_roll_rate"], r["cmd_wx"]) and same_f32(f["body_yaw_rate"], r["cmd_wz"])
        assert math.isfinite(float(f["thrust"]))


def test_global_position_int_goes_to_the_shared_ned_frame():
    """--mavlink-position global: lat/lon/alt through WGS-84 ECEF to NED about the shared origin (frames.py)."""
    from types import SimpleNamespace

    from fwformation.backends.mavlink import MavlinkBackend
    from fwformation.geometry.frames import ned_to_geodetic

    lat0, lon0 = math.radians(47.397742), math.radians(8.545594)
    mav = mavutil.mavlink.MAVLink(None)
    links = []
    truth = np.array([[1200.0, -850.0, -150.0], [-30.0, 45.0, -95.0]])
    for p in truth:
        lat, lon, alt = ned_to_geodetic(p, lat0, lon0, 0.0)
        g = mav.global_position_int_encode(0, int(round(math.degrees(lat) * 1e7)), int(round(math.degrees(lon) * 1e7)),
                                           int(round(alt * 1000)), 0, 2000, -150, 30, 0)
        a = mav.attitude_quaternion_encode(0, *euler_to_quat(0.1, 0.05, -0.2), 0, 0, 0)
        links.append(SimpleNamespace(latest={"GLOBAL_POSITION_INT": (10.0, g), "ATTITUDE_QUATERNION": (10.0, a)}))
    be = MavlinkBackend(SimpleNamespace(links=links), position="global")
    p, v, R, air, age = be._measure(10.0)
    assert p == pytest.approx(truth, abs=0.02)  # 1e-7 deg and mm resolution
    assert v == pytest.approx(np.array([[20.0, -1.5, 0.3]] * 2))
    assert R[0] == pytest.approx(euler_to_R(0.1, 0.05, -0.2), abs=1e-6)
    assert air == pytest.approx([np.linalg.norm([20.0, -1.5, 0.3])] * 2) and np.all(age == 0)


@pytest.mark.parametrize("field, value, what", [
    ("q1", float("inf"), "ATTITUDE_QUATERNION"), ("q1", float("nan"), "ATTITUDE_QUATERNION"),
    ("q1", 0.0, "ATTITUDE_QUATERNION"),  # with q2..q4 zero too: no rotation (it was taken as level)
    ("x", float("nan"), "LOCAL_POSITION_NED"), ("vz", float("inf"), "LOCAL_POSITION_NED"),
    ("airspeed", float("inf"), "VFR_HUD airspeed"),
])
def test_telemetry_that_is_not_a_state_ends_the_run_naming_the_vehicle(field, value, what):
    """Found by fuzzing with fake vehicles: an inf quaternion was recorded as NaN attitudes and an inf airspeed as
    data in a run that ended `ok`; a zero or NaN quaternion was silently flown as wings level."""
    from types import SimpleNamespace

    from fwformation.backends.mavlink import MavlinkBackend
    from fwformation.errors import SimulationFault

    pos = SimpleNamespace(x=1.0, y=2.0, z=-100.0, vx=20.0, vy=0.0, vz=0.0, time_boot_ms=1000)
    att = SimpleNamespace(q1=1.0, q2=0.0, q3=0.0, q4=0.0)
    hud = SimpleNamespace(airspeed=21.0)
    link = SimpleNamespace(agent="F1", sysid=2, url="udpout:127.0.0.1:9",
                           latest={"LOCAL_POSITION_NED": (0.0, pos), "ATTITUDE_QUATERNION": (0.0, att), "VFR_HUD": (0.0, hud)})
    be = MavlinkBackend.__new__(MavlinkBackend)
    be.links, be._pos_type, be.position = [link], "LOCAL_POSITION_NED", "local"
    p, _, R, air, _ = be._measure(0.0)  # the good state passes
    assert np.allclose(R[0], np.eye(3)) and air[0] == 21.0 and p[0][2] == -100.0
    for m in (pos, att, hud):
        if hasattr(m, field):
            setattr(m, field, value)
    with pytest.raises(SimulationFault, match=f"vehicle F1 \\(system id 2\\) sent a {what} that is not finite") as exc:
        be._measure(0.0)
    assert exc.value.agent == "F1"


def test_a_vehicle_clock_that_goes_back_ends_a_run_on_the_vehicles_clocks():
    """Found by fuzzing: a time_boot_ms that wrapped at 2**32 ms (or a restart, 7.5 s back) hung the run past every
    timeout (it waited for the clock to come round again), or froze it and ended `ok`. It is a fault naming it."""
    from types import SimpleNamespace

    from fwformation.backends.mavlink import MavlinkBackend
    from fwformation.errors import SimulationFault

    link = SimpleNamespace(agent="F1", sysid=2, url="udpout:127.0.0.1:9", clock_went_back=(4294967.3, 0.0),
                           peer_heartbeat_wall=10.0, boot_wall=10.0, latest={"LOCAL_POSITION_NED": (10.0, None)})
    be = MavlinkBackend.__new__(MavlinkBackend)
    be.links, be._pos_type, be.clock, be.lost_after_s, be.speedup = [link], "LOCAL_POSITION_NED", "vehicle", 3.0, 1.0
    with pytest.raises(SimulationFault, match=r"vehicle F1 \(system id 2\): its clock \(time_boot_ms\) went back from "
                                              r"4294967.3 s to 0.0 s") as exc:
        be._check_lost(10.5)
    assert exc.value.agent == "F1"
    link.clock_went_back = None
    be._check_lost(10.5)  # fresh and forward: nothing


def test_vehicles_that_never_answer_leave_the_output_directory_as_it_was(tmp_path, capsys):
    """Found by fuzzing: `run --backend mavlink` made its links after it had locked and cleared --out, so a refusal
    (exit 2, no vehicle within --mavlink-timeout) deleted the earlier run's files and wrote a summary.json of its
    own. The links are now made first: exit 2 writes nothing."""
    from fwformation import cli

    path = write(tmp_path, SMALL)
    out = tmp_path / "o"
    assert cli.main(["run", str(path), "--out", str(out), "--no-plots"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    capsys.readouterr()
    ports = []
    for _ in range(3):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        ports.append(s.getsockname()[1])
        s.close()
    argv = ["run", str(path), "--backend", "mavlink", "--out", str(out), "--no-plots", "--mavlink-timeout", "1"]
    for p in ports:
        argv += ["--mavlink", f"udpout:127.0.0.1:{p}"]
    code = cli.main(argv)
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and err.startswith("error: "), err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
