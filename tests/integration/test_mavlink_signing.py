"""MAVLink 2 signing: the key file, our signed stream, and a signed `fwformation vehicle` that drops the rest.

The signature is checked by pymavlink's own implementation on the receiving
side (a listener holding the key accepts only messages whose SHA-256 signature
and timestamp check out; one with another key accepts none). The vehicle test
sends the same roll target unsigned, signed with a wrong key and signed with
the right one, and reads what the emulated ArduPlane flies (its
NAV_CONTROLLER_OUTPUT): only the last changes it. The same on ArduPlane SITL
is in tests/integration/test_sitl.py.
"""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from fwformation import cli  # noqa: E402
from fwformation.io.mavlink import MavlinkError  # noqa: E402
from fwformation.io.mavlink_signing import load_key, sign_link, signing_timestamp  # noqa: E402

from helpers import SMALL, write  # noqa: E402

KEY = bytes(range(7, 39))
WRONG = bytes(range(100, 132))


@pytest.fixture
def key_file(tmp_path):
    p = tmp_path / "key"
    p.write_bytes(KEY)
    return p


def test_key_files_raw_hex_and_bad_ones(tmp_path):
    raw = tmp_path / "raw"
    raw.write_bytes(KEY)
    hexf = tmp_path / "hex"
    hexf.write_text(KEY.hex() + "\n")
    assert load_key(raw) == KEY and load_key(hexf) == KEY
    for name, content, why in (("short", b"x" * 31, "expected 32 bytes"), ("long", b"x" * 33, "got 33 bytes"),
                               ("hex", b"ab" * 20, "needs 64 digits, got 40"), ("zero", bytes(32), "all zero")):
        p = tmp_path / name
        p.write_bytes(content)
        with pytest.raises(MavlinkError, match=why) as exc:
            load_key(p)
        assert str(exc.value).startswith(f"{p}: ")
    with pytest.raises(MavlinkError, match="not found"):
        load_key(tmp_path / "none")
    import os

    os.mkfifo(tmp_path / "fifo")  # a named pipe would block the open for ever: refused at once
    for p, why in ((tmp_path / "fifo", "must be a regular file"), (tmp_path, "must be a regular file")):
        with pytest.raises(MavlinkError, match=why):
            load_key(p)
    assert abs(signing_timestamp(1420070400 + 12.5) - 1_250_000) <= 1  # 10 us units since 2015-01-01 UTC


def test_a_bad_key_file_exits_2_with_one_line(tmp_path, capsys):
    bad = tmp_path / "k"
    bad.write_bytes(b"short")
    for argv in (["run", write(tmp_path, SMALL), "--out", tmp_path / "o", "--mavlink", "udpout:127.0.0.1:9", "--mavlink-stride", "1",
                  "--mavlink-signing-key", bad],
                 ["vehicle", "--url", "udpin:127.0.0.1:1", "--signing-key", bad]):
        code = cli.main([str(a) for a in argv])
        err = capsys.readouterr().err
        assert code == 2 and err.startswith("error: ") and f"{bad}: not a signing key" in err and err.count("\n") == 1, err


def _listener(key=None):
    conn = mavutil.mavlink_connection("udpin:127.0.0.1:0")
    if key is not None:
        conn.setup_signing(key, sign_outgoing=False, allow_unsigned_callback=lambda m, i: False)
    conn.mav.robust_parsing = True
    return conn


def test_every_message_we_send_is_signed_with_the_key(tmp_path, capsys, key_file):
    right, wrong = _listener(KEY), _listener(WRONG)
    try:
        urls = [f"udpout:127.0.0.1:{c.port.getsockname()[1]}" for c in (right, wrong)]
        out = tmp_path / "o"
        scn = write(tmp_path, SMALL.replace("  - {id: F2, parents: [L, F1], weights: [0.5], offset: [-10, 10, 0],\n"
                                            "     initial_error: {position: [-2, 2, -1]}}\n", ""))
        argv = ["run", scn, "--out", out, "--no-plots", "--mavlink-sysid", "4", "--mavlink-signing-key", key_file]
        for u in urls:
            argv += ["--mavlink", u]
        assert cli.main([str(a) for a in argv]) == 0, capsys.readouterr().err
        time.sleep(0.2)
        got = {"right": [], "wrong": [], "wrong_bad": 0}
        for name, c in (("right", right), ("wrong", wrong)):
            while True:
                m = c.recv_match(blocking=False)
                if m is None:
                    break
                if m.get_type() == "BAD_DATA":
                    got["wrong_bad" if name == "wrong" else "right_bad"] = got.get(name + "_bad", 0) + 1
                else:
                    got[name].append(m)
        sats = [m for m in got["right"] if m.get_type() == "SET_ATTITUDE_TARGET"]
        assert len(sats) == 101 and all(m._signed for m in got["right"]) and right.mav.signing.goodsig_count == len(got["right"])
        assert {m._link_id for m in got["right"]} == {0}
        assert got["wrong"] == [] and wrong.mav.signing.badsig_count >= 101  # F1's stream: every signature fails there
    finally:
        right.close()
        wrong.close()


def test_signed_vehicle_flies_only_signed_setpoints(key_file):
    from test_mavlink_loop import OneVehicle, q_of

    v = OneVehicle("--autopilot", "ardupilot", "--signing-key", str(key_file))
    try:
        sign_link(v.c, KEY, 3)  # our side signs; switched off / re-keyed per phase below
        sg = v.c.mav.signing
        phases = {}
        for name, signed, key in (("unsigned", False, KEY), ("wrong key", True, WRONG), ("signed", True, KEY)):
            sg.sign_outgoing, sg.secret_key = signed, key
            t0 = time.monotonic()
            v.fly(1.5, lambda k: v.c.mav.set_attitude_target_send(k * 20, 9, 1, 0x84, q_of(-25, 3, 0), 0, 0, 0, 0.5))
            sg.sign_outgoing, sg.secret_key = True, KEY
            phases[name] = [m.nav_roll for m in v.after("nav", t0 + 0.5)]
            signed_back = [m._signed for m in v.after("nav", t0 + 0.5)]
        assert phases["unsigned"] and np.all(np.array(phases["unsigned"]) == 0.0)  # wings level: nothing was flown
        assert phases["wrong key"] and np.all(np.array(phases["wrong key"]) == 0.0)
        assert phases["signed"] and np.allclose(phases["signed"], -25.0, atol=0.01)
        assert signed_back and all(signed_back)  # and it signs what it sends (checked with our key)
    finally:
        v.c.close()
        from test_mavlink_loop import stop

        assert stop(v.proc) == 143  # stopped by SIGTERM (docs/cli.md)
    log = v.proc.stderr.read()
    assert "signed messages accepted" in log and "unsigned or wrongly signed rejected" in log
    rejected = int(log.split(" signed messages accepted, ")[1].split(" unsigned")[0])
    assert rejected >= 2 * 50, log  # both bad phases' setpoints (1.5 s at 50 Hz each, less start-up)


def test_takeover_sends_setup_signing_to_a_disarmed_vehicle_then_signs(tmp_path, capsys, key_file):
    """--mavlink-takeover with a key: SETUP_SIGNING (with the key and a current timestamp) before the arm and mode
    commands, to a vehicle whose heartbeat says disarmed; every message is signed with the key."""
    from test_mavlink import FakeAutopilot, run_threaded

    class Disarmed(FakeAutopilot):
        def tick(self):
            now = time.monotonic()
            if self.ls.msgs and now >= self.next:
                self.ls.conn.mav.heartbeat_send(1, 12, 1, self.custom_mode, 3)  # custom mode, not armed
                self.next = now + 0.2

    peers = [Disarmed(20 + k) for k in range(3)]
    argv = ["run", write(tmp_path, SMALL), "--out", tmp_path / "o", "--no-plots", "--realtime", "--mavlink-takeover",
            "--mavlink-signing-key", key_file]
    for p in peers:
        argv += ["--mavlink", p.ls.url]
    t_before = signing_timestamp()
    code = run_threaded(argv, [p.ls for p in peers], while_running=lambda: [p.tick() for p in peers])
    assert code == 0, capsys.readouterr().err
    for p in peers:
        kinds = [(m.get_type(), getattr(m, "command", None)) for _, m in p.ls.msgs]
        i_setup = kinds.index(("SETUP_SIGNING", None))
        setup = p.ls.msgs[i_setup][1]
        assert bytes(setup.secret_key) == KEY and setup.target_system == p.sysid
        assert t_before <= setup.initial_timestamp <= signing_timestamp()
        assert kinds.index(("COMMAND_LONG", 400)) > i_setup and kinds.index(("COMMAND_LONG", 176)) > i_setup
        # every message, before and after it, checks out with the key (pymavlink's verifier, timestamps in order)
        dec = mavutil.mavlink.MAVLink(None)
        dec.signing.secret_key, dec.signing.allow_unsigned_callback = KEY, None
        assert all(len(dec.parse_buffer(bytearray(m._msgbuf))) == 1 for _, m in p.ls.msgs)
        assert dec.signing.goodsig_count == len(p.ls.msgs) > 100
        p.ls.close()
