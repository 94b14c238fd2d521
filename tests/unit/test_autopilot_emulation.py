"""The emulated autopilots against a decoded stream and an independent reading of ArduPlane's and PX4's rules.

The stream is what our profiles send (VehicleLink's senders, packed by pymavlink) decoded again by
pymavlink's parser; the expected targets are computed here from the rules as ArduPlane's C++ states them
(``GCS_MAVLINK_Plane::handle_set_attitude_target``: the mask inverted, ``attitude_mask = inv & 0b10000111``;
``ModeGuided::update``; ``Plane::update_load_factor``), written out independently of the module. The same
stream against ArduPlane SITL itself: tests/integration/test_sitl.py.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from fwformation.io.autopilot_emulation import ArduPlaneGuided, Px4Offboard, ardupilot_axes  # noqa: E402
from fwformation.io.mavlink import MASK_ARDUPILOT, MASK_ARDUPILOT_TECS, MASK_PX4, MASK_PX4_RATES, euler_to_quat  # noqa: E402


def expected_axes(mask):
    """ArduPlane's reading, bit by bit from its source (not via the module)."""
    inverted = (~mask) & 0xFF
    am = inverted & 0x87
    all_angles = am == 0x80
    return ((am & 0x81) != 0 or all_angles, (am & 0x82) != 0 or all_angles, (am & 0x84) != 0 or all_angles,
            (inverted & 0x40) != 0)


def test_every_type_mask_is_read_as_arduplane_reads_it():
    for mask in range(256):
        assert ardupilot_axes(mask) == expected_axes(mask), hex(mask)
    # the profiles' masks: 0x84 roll + pitch + thrust (no yaw), 0x47 roll + pitch + yaw, no thrust, 0x07 everything
    assert ardupilot_axes(MASK_ARDUPILOT) == (True, True, False, True)
    assert ardupilot_axes(MASK_ARDUPILOT_TECS) == (True, True, True, False)
    assert ardupilot_axes(MASK_PX4) == (True, True, True, True)


def _decoded(mask, roll, pitch, yaw, thrust, rates=(0.0, 0.0, 0.0)):
    enc = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    msg = enc.set_attitude_target_encode(0, 1, 1, mask, list(euler_to_quat(roll, pitch, yaw)), *rates, thrust)
    buf = msg.pack(enc)
    dec = mavutil.mavlink.MAVLink(None)
    out = dec.parse_buffer(buf)
    assert len(out) == 1
    return out[0]


def test_arduplane_targets_of_a_decoded_stream():
    rng = np.random.default_rng(13)
    for _ in range(300):
        mask = int(rng.choice([MASK_ARDUPILOT, MASK_ARDUPILOT_TECS, MASK_PX4, 0x80, 0xC6, 0x00]))
        roll, pitch, yaw = rng.uniform(-1.5, 1.5), rng.uniform(-0.7, 0.7), rng.uniform(-math.pi, math.pi)
        thrust = float(rng.uniform(0, 1))
        air = float(rng.uniform(8, 30))
        m = _decoded(mask, roll, pitch, yaw, thrust)
        emu = ArduPlaneGuided()
        assert emu.set_attitude_target(m, 10.0)
        tg = emu.targets(11.0, air)
        use_r, use_p, use_y, use_t = expected_axes(mask)
        # ModeGuided::update: nav_roll = constrain(roll, roll_limit); update_load_factor's limit at this airspeed
        n_max = air / 10.0
        lim = 65.0 if n_max >= 1 / math.sqrt(math.cos(math.radians(65))) else (
            25.0 if n_max <= 1 else max(math.degrees(math.acos(1 / n_max ** 2)), 25.0))
        r_deg = math.degrees(roll)
        if use_r:
            assert math.degrees(tg.roll) == pytest.approx(max(-lim, min(lim, r_deg)), abs=1e-3)
        else:
            assert tg.roll is None
        if use_p:
            assert math.degrees(tg.pitch) == pytest.approx(max(-20.0, min(25.0, math.degrees(pitch))), abs=1e-3)
        else:
            assert tg.pitch is None
        if use_y:  # the yaw in centidegrees is the rudder servo output, +-4500
            assert tg.rudder * 4500 == pytest.approx(max(-4500, min(4500, math.degrees(yaw) * 100)), abs=0.5)
        else:
            assert tg.rudder is None
        if use_t:
            assert tg.throttle == pytest.approx(np.float32(thrust), abs=1e-6)
        else:
            assert tg.throttle is None


def test_arduplane_timeout_modes_and_speed_commands():
    emu = ArduPlaneGuided(speed=20.0)
    emu.set_attitude_target(_decoded(MASK_ARDUPILOT_TECS, 0.2, 0.05, 0.0, 0.3), 5.0)
    assert emu.targets(7.999).roll == pytest.approx(0.2, abs=1e-6) and emu.targets(7.999).rudder == pytest.approx(0.0, abs=1e-6)
    assert emu.targets(8.0).roll is None  # millis() - last < 3000: at 3000 ms it is dropped
    emu.set_mode(12)  # LOITER: ignored, and the forced targets are forgotten on every mode change
    assert not emu.set_attitude_target(_decoded(MASK_ARDUPILOT_TECS, 0.2, 0.0, 0.0, 0.3), 9.0) and emu.ignored == 1
    assert emu.targets(9.1).roll is None
    assert emu.command(43000, (0, 15.0, 0, 0), 9.2) == 4  # GUIDED_CHANGE_SPEED: GUIDED only
    assert emu.command(178, (0, 15.0, -1, 0), 9.2) == 0 and emu.speed == 15.0
    emu.set_mode(15)
    for cmd, v, want in ((178, 9.9, 4), (178, 30.0, 0), (178, 30.1, 4), (43000, 10.0, 0), (43000, 31.0, 4)):
        assert emu.command(cmd, (0, v, 0, 0), 10.0) == want, (cmd, v)
    assert emu.speed == 10.0  # the last accepted


def test_px4_attitude_rates_and_offboard_loss():
    emu = Px4Offboard()
    emu.set_attitude_target(_decoded(MASK_PX4, 1.2, -0.8, 2.0, 0.7), 1.0)
    tg = emu.targets(1.5)
    assert tg.roll == pytest.approx(math.radians(50)) and tg.pitch == pytest.approx(math.radians(-30))  # FW_R_LIM, FW_P_LIM
    assert tg.rudder is None and tg.rates is None and tg.throttle == pytest.approx(0.7, abs=1e-6)  # yaw ignored
    emu.set_attitude_target(_decoded(MASK_PX4_RATES, 0, 0, 0, 0.4, rates=(0.1, -0.2, 0.3)), 2.0)
    tg = emu.targets(2.5)
    assert tg.rates == pytest.approx((0.1, -0.2, 0.3), abs=1e-6) and tg.roll is None and tg.throttle == pytest.approx(0.4, abs=1e-6)
    assert emu.targets(3.0).rates is not None and emu.targets(3.01).rates is None  # COM_OF_LOSS_T 1 s
    emu.set_mode(4)
    assert not emu.set_attitude_target(_decoded(MASK_PX4, 0.1, 0, 0, 0.5), 4.0) and emu.targets(4.1).roll is None


def _raw(mask, q, rates, thrust):
    """A SET_ATTITUDE_TARGET with these fields as they come off the wire (floats, NaN and inf included)."""
    enc = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    out = mavutil.mavlink.MAVLink(None).parse_buffer(enc.set_attitude_target_encode(0, 1, 1, mask, q, *rates, thrust).pack(enc))
    assert len(out) == 1
    return out[0]


@pytest.mark.parametrize("bad, q, rates, thrust", [
    ("q", [math.nan, 0, 0, 0], (0, 0, 0), 0.5), ("q", [1, math.inf, 0, 0], (0, 0, 0), 0.5), ("q", [0, 0, 0, 0], (0, 0, 0), 0.5),
    ("rates", [1, 0, 0, 0], (math.nan, 0, 0), 0.5), ("rates", [1, 0, 0, 0], (0, -math.inf, 0), 0.5),
    ("thrust", [1, 0, 0, 0], (0, 0, 0), math.nan),
])
def test_a_setpoint_with_numbers_that_cannot_be_flown_is_dropped(bad, q, rates, thrust):
    """Found by fuzzing the vehicle as a hostile peer: NaN passed the clamps as their upper limit (``min(hi, nan)``
    is ``hi``: a NaN quaternion was flown as a full bank, a NaN thrust as full power) and NaN body rates reached the
    FDM (the vehicle ended as "the JSBSim state is not finite"). Both autopilots drop such a setpoint when its mask
    uses the field (the last good one stays, its timeout applies), and take it when the mask ignores the field."""
    uses = {  # (emulation, mask) -> the fields that mask uses
        ("px4", MASK_PX4): {"q", "thrust"}, ("px4", MASK_PX4_RATES): {"rates", "thrust"},
        ("ardupilot", 0x00): {"q", "thrust"}, ("ardupilot", MASK_ARDUPILOT_TECS): {"q"},
    }
    for (kind, mask), used in uses.items():
        emu = Px4Offboard() if kind == "px4" else ArduPlaneGuided()
        assert emu.set_attitude_target(_decoded(mask, 0.1, 0.05, 0.0, 0.4, rates=(0.05, 0.0, 0.0)), 1.0)
        before = emu.targets(1.2)
        taken = emu.set_attitude_target(_raw(mask, q, rates, thrust), 1.1)
        if bad in used:
            assert not taken and emu.ignored == 1 and emu.targets(1.2) == before, (kind, mask)
        else:
            assert taken and emu.ignored == 0, (kind, mask)


def test_a_speed_command_that_is_not_a_number_is_refused():
    """DO_CHANGE_SPEED with NaN or inf crashed the vehicle (``int(nan)``); it is MAV_RESULT_FAILED and the speed stays."""
    emu = ArduPlaneGuided(speed=20.0)
    for params in ((math.nan, 25.0, -1, 0), (0, math.nan, -1, 0), (0, math.inf, -1, 0), (math.inf, 25.0, -1, 0)):
        assert emu.command(178, params, 1.0) == 4 and emu.command(43000, params, 1.0) == 4
    assert emu.speed == 20.0
