"""Attitude shaping for MAVLink setpoints: the roll and pitch targets a fixed-wing autopilot is sent
for the formation's commanded rates (the rules are in :mod:`fwformation.io.mavlink`'s docstring,
*Profiles*)."""

from __future__ import annotations

import math

import numpy as np

from fwformation.constants import GRAVITY_MPS2
from fwformation.geometry.frames import R_to_euler, euler_to_quat

__all__ = ["AttitudeTargets"]


class AttitudeTargets:
    """Roll and pitch targets from the commanded rates (see the module docstring).

    Parameters
    ----------
    max_bank_rad : float
        Bank limit of the targets, rad.
    pitch_limits_rad : (float, float)
        Pitch target range (min, max), rad: the autopilot's own limits.
    """

    PITCH_LEASH_RAD = 0.35
    MAX_PITCH_RAD = math.radians(25.0)
    TURN_KI = 0.5  # 1/s: integral of the turn-rate error added to the commanded heading rate
    TURN_I_MAX = 0.15  # rad/s: bound of that correction
    TURN_TAU_S = 0.5  # s: low-pass of the measured turn rate

    def __init__(self, max_bank_rad: float = math.radians(35.0), pitch_limits_rad=None):
        self.max_bank = float(max_bank_rad)
        lo, hi = pitch_limits_rad if pitch_limits_rad is not None else (-self.MAX_PITCH_RAD, self.MAX_PITCH_RAD)
        self.pitch_min, self.pitch_max = float(lo), float(hi)
        self.theta_t = None
        self.course_prev = None
        self.turn_rate = None  # measured heading rate of the frame's x axis, filtered
        self.turn_i = 0.0

    def update(self, omega, R_frame, speed: float, dt: float, alpha: float = 0.0, heading=None):
        """One step of the targets.

        Parameters
        ----------
        omega : array, shape (3,)
            Commanded angular rates of the controlled (flight-path) frame, rad/s.
        R_frame : array, shape (3, 3)
            The controlled frame, body -> NED.
        speed : float
            Airspeed, m/s (for the coordinated-turn bank).
        dt : float
            Time since the last update, s.
        alpha : float
            Measured angle of attack (body pitch minus flight-path angle), rad.
        heading : float, optional
            The yaw to put in ``q`` (rad); default the frame's own yaw.

        Returns
        -------
        (q, roll, pitch, yaw)
            The quaternion (w, x, y, z) to send and its Euler angles, rad.
        """
        phi, theta, psi = R_to_euler(np.asarray(R_frame, dtype=float))
        p, q, r = (float(w) for w in omega[:3])
        theta_dot = q * math.cos(phi) - r * math.sin(phi)
        psi_dot = (q * math.sin(phi) + r * math.cos(phi)) / max(math.cos(theta), 0.2)
        if self.theta_t is None:
            self.theta_t = float(theta)
        self.theta_t += theta_dot * dt
        self.theta_t = min(max(self.theta_t, theta - self.PITCH_LEASH_RAD), theta + self.PITCH_LEASH_RAD)
        self.theta_t = min(max(self.theta_t, self.pitch_min), self.pitch_max)
        # the turn rate the bank gives is the airframe's and its autopilot's (ArduPlane SITL's plane turns at about
        # 0.7 g tan(phi) / V): close the loop on the measured course rate of the frame's x axis
        R = np.asarray(R_frame, dtype=float)
        course = math.atan2(R[1, 0], R[0, 0])
        if self.course_prev is not None and dt > 0:
            rate = ((course - self.course_prev + math.pi) % (2 * math.pi) - math.pi) / dt
            if self.turn_rate is None:
                self.turn_rate = rate
            self.turn_rate += min(dt / self.TURN_TAU_S, 1.0) * (rate - self.turn_rate)
        self.course_prev = course
        want = psi_dot + self.turn_i
        bank_free = math.atan(max(speed, 0.0) * want / GRAVITY_MPS2)
        bank = min(max(bank_free, -self.max_bank), self.max_bank)
        e_turn = 0.0 if self.turn_rate is None else psi_dot - self.turn_rate
        if dt > 0 and not (bank != bank_free and e_turn * bank_free > 0):  # no wind-up against the bank limit
            self.turn_i = min(max(self.turn_i + self.TURN_KI * e_turn * dt, -self.TURN_I_MAX), self.TURN_I_MAX)
        pitch = min(max(self.theta_t + alpha, self.pitch_min), self.pitch_max)
        yaw = float(psi if heading is None else heading)
        return euler_to_quat(bank, pitch, yaw), bank, pitch, yaw
