"""Inner loops: from the formation controller's twist commands to surface deflections.

The kinematic controller (Theorem 3) commands a body twist ``(omega, v)`` for a
*controlled frame* that moves along its own x-axis. A real aircraft's body x
is not its velocity (angle of attack, sideslip), and gravity pulls it off any
path it does not hold with lift. Two mappings, both here, both measured
(``tools/inner_loop_report.py``):

``path`` (the default)
    The controlled frame is the **flight-path frame**: x along the inertial
    velocity, its roll about that axis free (the paper's free ``phi_bar``) and
    integrated from the commanded ``omega_x`` by the backend. The commanded
    ``omega_y, omega_z`` ask the velocity vector to turn, that is a normal
    acceleration ``a_n = V (omega_z y_p - omega_y z_p)`` (world frame). With
    gravity the lift must supply the specific force ``f_n = a_n - g_perp``
    (``g_perp``: gravity normal to the velocity), so

    * the **bank** loop rolls the lift axis onto ``f_n``: the error is the signed
      angle about the velocity from the present lift axis to ``f_n``; a
      proportional bank-angle law gives a roll-rate command (limited to the
      airframe's bank limit), a PI roll-rate loop drives the ailerons;
    * the **load-factor** loop asks only for the part of ``f_n`` that lies along
      the *present* lift axis, ``n_cmd = f_n . l / g`` (a lift pulled before the
      aircraft has banked would climb it steeply and loop it), PI on the
      measured load factor ``Nz`` plus pitch-rate damping about the rate the
      turning path needs, drives the elevator;
    * the **rudder** keeps sideslip near zero and damps yaw about the path's
      yaw rate;
    * the **throttle** holds the commanded speed along the path (inertial speed,
      which is what the kinematic frame's ``v`` is), PI plus a climb
      feed-forward ``k * sin(gamma)``, and optionally (``thr_kd``) minus a
      feedback on the along-path acceleration, the lead an engine whose thrust
      lags the throttle needs (the stock c172p).

``rate``
    The controlled frame is the **body frame**: the commanded ``omega`` are body
    rates ``p, q, r`` tracked by PI loops on aileron, elevator and rudder, and
    ``v`` is airspeed tracked on throttle. Simple and faithful to the letter
    of the kinematic model, it leaves a large error: body x is not the
    velocity (alpha of several degrees) and nothing holds the path against
    gravity.

Every loop has output saturation at the surface limits (command plus trim
within [-1, 1]), anti-windup (an integrator does not grow while its output
is saturated in the direction that would make it worse) and the trim as
feed-forward: the surfaces' trims stay in the FCS trim properties, the
throttle's is the integrator's starting value. Surface rate limits are the
JSBSim actuators' (see the airframe XML). Gains and limits come from the
airframe's YAML (``autopilot:``), never from code.

All arrays are batched over the M aircraft of a backend: shape ``(M,)`` or ``(M, 3)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fwformation.geometry.lie import cross3
from fwformation.sim.pi import pi_step_batch

__all__ = ["GRAVITY_MPS2", "Measurement", "SurfaceCommand", "PathAutopilot", "RateAutopilot", "make_autopilot", "PATH_FRAME_LOOPS"]

from fwformation.constants import GRAVITY_MPS2  # noqa: E402


@dataclass
class Measurement:
    """What the inner loop reads from the aircraft, SI units, batched over M aircraft."""

    v_ned: np.ndarray  # (M, 3) inertial velocity, m/s
    a_ned: np.ndarray  # (M, 3) inertial acceleration estimate, m/s^2
    R_body: np.ndarray  # (M, 3, 3) body attitude (FRD -> NED)
    pqr: np.ndarray  # (M, 3) body rates, rad/s
    airspeed: np.ndarray  # (M,) true airspeed, m/s
    alpha: np.ndarray  # (M,) rad
    beta: np.ndarray  # (M,) rad
    nz: np.ndarray  # (M,) load factor along body -z (1 in level flight)
    altitude_m: np.ndarray | None = None  # (M,) above sea level (the energy loop's air density); None: sea level


@dataclass
class SurfaceCommand:
    """Normalised commands written to the FCS (added to the trims there), batched."""

    aileron: np.ndarray
    elevator: np.ndarray
    rudder: np.ndarray
    throttle: np.ndarray


#: gains an airframe's YAML may leave out, and the value they then take
OPTIONAL_GAINS = {"thr_kd": 0.0}


def _gain_arrays(gains: list, names) -> dict:
    return {n: np.array([float(g[n]) if n in g or n not in OPTIONAL_GAINS else OPTIONAL_GAINS[n] for g in gains])
            for n in names}


class _Base:
    """Shared: limits from the trims, throttle PI."""

    def __init__(self, gains: list, limits: list, trims: dict, dt_s: float):
        self.dt = float(dt_s)
        self.m = len(gains)
        self.trim = {k: np.asarray(v, dtype=float) for k, v in trims.items()}  # roll, pitch, yaw, throttle
        self.max_bank = np.array([float(l["max_bank_rad"]) for l in limits])
        self.max_n = np.array([float(l["max_load_factor"]) for l in limits])
        self.alpha_max = np.array([float(l["alpha_max_rad"]) for l in limits])
        # surface output ranges so that command + trim stays within [-1, 1]
        self.ail_lo, self.ail_hi = -1.0 - self.trim["roll"], 1.0 - self.trim["roll"]
        self.ele_lo, self.ele_hi = -1.0 - self.trim["pitch"], 1.0 - self.trim["pitch"]
        self.rud_lo, self.rud_hi = -1.0 - self.trim["yaw"], 1.0 - self.trim["yaw"]
        self.i_thr = np.zeros(self.m)

    def _throttle(self, v_err, climb_sin, g, v_dot=None):
        """PI on the speed error with the climb feed-forward and, where the gains have a ``thr_kd``, a
        feedback on the measured along-path acceleration ``v_dot`` (m/s^2): damping for engines whose
        thrust lags the throttle (a derivative on the measurement, so a speed-command step does not kick)."""
        ff = self.trim["throttle"] + g["thr_climb_ff"] * climb_sin
        if v_dot is not None and "thr_kd" in g:
            ff = ff - g["thr_kd"] * v_dot
        u, self.i_thr = pi_step_batch(v_err, self.i_thr, g["thr_kp"], g["thr_ki"], self.dt, 0.0, 1.0, ff)
        return u


class PathAutopilot(_Base):
    """The flight-path mapping (see the module docstring)."""

    GAINS = ("bank_kp", "p_kp", "p_ki", "p_max", "n_kp", "n_ki", "q_kd", "beta_kp", "r_kd",
             "acc_ki", "acc_i_max", "thr_kp", "thr_ki", "thr_climb_ff", "thr_kd")

    def __init__(self, gains, limits, trims, dt_s):
        super().__init__(gains, limits, trims, dt_s)
        self.g = _gain_arrays(gains, self.GAINS)
        self.i_p = np.zeros(self.m)
        self.i_n = np.zeros(self.m)
        self.i_acc = np.zeros((self.m, 3))

    def update(self, meas: Measurement, R_path: np.ndarray, omega_cmd: np.ndarray, v_cmd: np.ndarray):
        """One inner-loop step.

        Parameters
        ----------
        meas : Measurement
        R_path : array, shape (M, 3, 3)
            The flight-path frames (x along the velocity).
        omega_cmd : array, shape (M, 3)
            Commanded twist rates of the path frame, rad/s.
        v_cmd : array, shape (M,)
            Commanded speed along the path, m/s.

        Returns
        -------
        SurfaceCommand, and a dict of diagnostics (bank and load-factor commands).
        """
        g = self.g
        dt = self.dt
        V = np.linalg.norm(meas.v_ned, axis=-1)
        x = R_path[..., 0]
        yp, zp = R_path[..., 1], R_path[..., 2]
        a_n = V[:, None] * (omega_cmd[:, 2:3] * yp - omega_cmd[:, 1:2] * zp)
        # integral action on the normal acceleration: what the loops below leave
        # (lift not quite along Nz, thrust, lag) is learnt and added, so the path
        # turns as commanded in the mean and the formation keeps no steady bias
        a_meas = meas.a_ned - np.sum(meas.a_ned * x, axis=-1, keepdims=True) * x
        self.i_acc += g["acc_ki"][:, None] * (a_n - a_meas) * dt
        self.i_acc -= np.sum(self.i_acc * x, axis=-1, keepdims=True) * x
        lim = g["acc_i_max"][:, None]
        self.i_acc = np.clip(self.i_acc, -lim, lim)
        a_n = a_n + self.i_acc
        grav = np.array([0.0, 0.0, GRAVITY_MPS2])
        g_perp = grav - np.sum(grav * x, axis=-1, keepdims=True) * x
        f_n = a_n - g_perp
        # present lift axis: -z_body, made normal to the velocity
        zb = meas.R_body[..., 2]
        lift = -(zb - np.sum(zb * x, axis=-1, keepdims=True) * x)
        lift /= np.maximum(np.linalg.norm(lift, axis=-1, keepdims=True), 1e-9)
        fn_norm = np.linalg.norm(f_n, axis=-1)
        f_dir = f_n / np.maximum(fn_norm, 1e-9)[:, None]
        # signed angle about the velocity from the lift axis to f_n
        d_bank = np.arctan2(np.sum(x * cross3(lift, f_dir), axis=-1), np.sum(lift * f_dir, axis=-1))
        d_bank = np.where(fn_norm > 1e-6, d_bank, 0.0)
        phi = np.arctan2(meas.R_body[:, 2, 1], meas.R_body[:, 2, 2])
        phi_cmd = np.clip(phi + d_bank, -self.max_bank, self.max_bank)
        p_cmd = np.clip(g["bank_kp"] * (phi_cmd - phi), -g["p_max"], g["p_max"])
        # the path frame's own rotation rate in the world, for the rate feed-forwards
        w_path_world = cross3(x, a_n) / np.maximum(V, 1.0)[:, None]
        p_ff = np.sum(w_path_world * meas.R_body[..., 0], axis=-1)
        q_ref = np.sum(w_path_world * meas.R_body[..., 1], axis=-1)
        r_ref = np.sum(w_path_world * meas.R_body[..., 2], axis=-1)
        p_err = p_cmd + p_ff - meas.pqr[:, 0]
        ail, self.i_p = pi_step_batch(p_err, self.i_p, g["p_kp"], g["p_ki"], dt, self.ail_lo, self.ail_hi)
        n_cmd = np.clip(np.sum(f_n * lift, axis=-1) / GRAVITY_MPS2, 0.0, self.max_n)
        # alpha protection: no more pull above the operating alpha limit
        n_cmd = np.where(meas.alpha > self.alpha_max, np.minimum(n_cmd, meas.nz), n_cmd)
        n_err = n_cmd - meas.nz
        # + elevator is nose down: the PI output is negated
        ele_pi, self.i_n = pi_step_batch(-n_err, self.i_n, g["n_kp"], g["n_ki"], dt, self.ele_lo, self.ele_hi,
                               ff=g["q_kd"] * (meas.pqr[:, 1] - q_ref))
        # + rudder is nose left: sideslip to the right (beta > 0) needs nose right
        rud = np.clip(-g["beta_kp"] * meas.beta + g["r_kd"] * (meas.pqr[:, 2] - r_ref), self.rud_lo, self.rud_hi)
        climb_sin = -x[:, 2]
        thr = self._throttle(v_cmd - V, climb_sin, g, np.sum(meas.a_ned * x, axis=-1))
        return SurfaceCommand(ail, ele_pi, rud, thr), {"bank_cmd_rad": phi_cmd, "n_cmd": n_cmd}


class RateAutopilot(_Base):
    """The body-rate mapping: PI rate loops on p, q, r and airspeed on throttle."""

    GAINS = ("rate_p_kp", "rate_p_ki", "rate_q_kp", "rate_q_ki", "rate_r_kp", "rate_r_ki", "thr_kp", "thr_ki", "thr_climb_ff")

    def __init__(self, gains, limits, trims, dt_s):
        super().__init__(gains, limits, trims, dt_s)
        self.g = _gain_arrays(gains, self.GAINS)
        self.i = np.zeros((self.m, 3))

    def update(self, meas: Measurement, R_frame, omega_cmd, v_cmd):
        """One inner-loop step: body-rate PI loops onto the commanded rates, throttle PI onto the speed; returns the surfaces."""
        g = self.g
        dt = self.dt
        e = omega_cmd - meas.pqr
        ail, self.i[:, 0] = pi_step_batch(e[:, 0], self.i[:, 0], g["rate_p_kp"], g["rate_p_ki"], dt, self.ail_lo, self.ail_hi)
        # + elevator gives q < 0 and + rudder gives r < 0: negate those errors
        ele, self.i[:, 1] = pi_step_batch(-e[:, 1], self.i[:, 1], g["rate_q_kp"], g["rate_q_ki"], dt, self.ele_lo, self.ele_hi)
        rud, self.i[:, 2] = pi_step_batch(-e[:, 2], self.i[:, 2], g["rate_r_kp"], g["rate_r_ki"], dt, self.rud_lo, self.rud_hi)
        climb_sin = -(meas.v_ned[:, 2] / np.maximum(np.linalg.norm(meas.v_ned, axis=-1), 1.0))
        thr = self._throttle(v_cmd - meas.airspeed, climb_sin, g)
        return SurfaceCommand(ail, ele, rud, thr), {}


#: the inner loops whose controlled frame is the flight-path frame
PATH_FRAME_LOOPS = ("path", "energy")


def make_autopilot(kind: str, gains: list, limits: list, trims: dict, dt_s: float, data: list | None = None):
    """A batched inner loop: ``kind`` is ``"path"``, ``"energy"`` or ``"rate"``.

    ``energy`` (:class:`fwformation.backends.jsbsim.energy.EnergyAutopilot`) needs each
    aircraft's whole airframe data (``data``: its ``energy:`` section and limits)."""
    if kind == "energy":
        from fwformation.backends.jsbsim.energy import EnergyAutopilot

        if data is None:
            raise ValueError("the energy inner loop needs the airframes' data")
        return EnergyAutopilot(data, trims, dt_s)
    if kind == "path":
        return PathAutopilot(gains, limits, trims, dt_s)
    if kind == "rate":
        return RateAutopilot(gains, limits, trims, dt_s)
    raise ValueError(f"inner loop must be 'path', 'energy' or 'rate', got {kind!r}")
