"""Own-state estimation: what each aircraft knows of itself.

Without a ``sensors:`` section every agent's controller (and, on the 6-DOF
backend, its inner loop) reads the true state. With one::

    sensors:
      gnss: {rate_hz: 10, sigma_pos_m: 1.0, sigma_vel_mps: 0.1, latency_s: 0.0}   # sigmas: a number or [n, e, d]
      imu: {accel_noise_mps2_rthz: 0.02}     # accelerometer white-noise density (m/s^2/sqrt(Hz))
      attitude: {sigma_deg: 0.5, rate_hz: 10}

each agent flies on an estimate; the recording keeps the truth and the
estimate's error beside it.

Position and velocity: a GNSS/INS Kalman filter
-----------------------------------------------
Per NED axis, a two-state filter ``x = (p, v)`` propagated every control step
by the accelerometer and corrected by GNSS fixes of position and velocity
(the loosely coupled GNSS/INS filter of a small autopilot, reduced to what the
formation needs):

* the truth is sampled at the control steps: ``p_k`` (the controlled frame's
  position), ``v_k = (p_k - p_{k-1}) / dt`` (the mean velocity over the step,
  which is what a Doppler GNSS velocity measures);
* the accelerometer measures the velocity increment of the step with white
  noise, ``dv_m = (v_k - v_{k-1}) + n``, ``n ~ N(0, q dt)``, ``q`` the noise
  density squared; prediction ``v <- v + dv_m``, ``p <- p + dt v``. This model
  is exact for the sampled truth, so the estimation error obeys
  ``e_k = F e_{k-1} + G n_k``, ``F = [[1, dt], [0, 1]]``, ``G = (dt, 1)``,
  whatever the aircraft does: the filter's covariance *is* the error's;
* a GNSS fix of the state at step ``s`` (``z = (p_s, v_s) + noise``, standard
  deviations ``sigma_pos_m``, ``sigma_vel_mps``; fixes at ``rate_hz``, the first
  one after ``t = 0``) arrives ``latency_s`` later (to the step). It is fused
  exactly, at its time of validity: the innovation is taken against the
  estimate the filter had at ``s`` (kept, and updated by any fix fused in
  between), and the correction carried to now by ``F^(k - s)``;
* it starts from a fix at ``t = 0``: ``P_0 = diag(sigma_pos^2, sigma_vel^2)``,
  the initial error drawn from it.

The gains do not depend on the flight, only on the schedule, so the
covariance recursion runs once before the flight (:func:`filter_design`) and
every agent's filter applies the same gains to its own measurements.
Neglected (and said so): the accelerometer's bias and the coupling of attitude
error into the acceleration (a real INS rotates the specific force with its
attitude estimate).

Attitude
--------
The attitude estimate is the truth turned by a small random rotation,
``R_est = R exp(n^)``, ``n ~ N(0, sigma^2 I_3)`` drawn ``attitude.rate_hz``
times a second and held in between (default 10 Hz): the output of an
attitude estimator whose error is correlated over about ``1 / rate_hz``, not
white at the control rate (``rate_hz: 1/dt`` makes it so). Why not a filter:
the formation's question is how attitude error propagates (through the slot
lever arm ``|p_bar| delta``), and a prescribed error of known size answers it
directly. The body rates and the air data (airspeed, alpha, beta, load
factor) are read true.

On the JSBSim backend the inner loop flies on the same estimate: its velocity
is the true velocity plus the filter's present velocity error, its attitude
(body and flight-path frames) the true one turned by the same ``exp(n^)``.

Random numbers: per agent its own xoshiro256** stream, seeded from a numpy
Generator with ``(scenario seed, 1102)``; normal deviates by the Ziggurat
method (Marsaglia and Tsang 2000), compiled with the filter
(:mod:`fwformation.sim.knowledge`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "GnssSpec",
    "AttitudeSpec",
    "SensorsSpec",
    "FilterDesign",
    "parse_sensors",
    "filter_design",
    "SENSOR_STREAM",
]

#: the second word of the sensors' seed sequence (the first is the scenario seed)
SENSOR_STREAM = 1102
DEFAULT_ACCEL_NOISE = 0.02  # m/s^2/sqrt(Hz): a small UAV's MEMS accelerometer with vibration
#: the slowest sampler a scenario may ask for (one sample in 11.6 days): slower ones underflow the step arithmetic
MIN_RATE_HZ = 1e-6


@dataclass(frozen=True)
class GnssSpec:
    """GNSS fixes: rate (Hz), per-axis (N, E, D) standard deviations (m, m/s), latency (s)."""

    rate_hz: float = 10.0
    sigma_pos_m: tuple = (1.0, 1.0, 1.0)
    sigma_vel_mps: tuple = (0.1, 0.1, 0.1)
    latency_s: float = 0.0


@dataclass(frozen=True)
class AttitudeSpec:
    """Attitude error: ``sigma_rad`` per axis of the rotation vector, redrawn ``rate_hz`` times a second."""

    sigma_rad: float = 0.0
    rate_hz: float = 10.0


@dataclass(frozen=True)
class SensorsSpec:
    """The ``sensors:`` section. ``gnss`` None: true position and velocity; ``attitude`` None: true attitude.

    ``accel_noise_mps2_rthz`` is the accelerometer's white-noise density (the filter's process noise).
    """

    gnss: GnssSpec | None = None
    attitude: AttitudeSpec | None = None
    accel_noise_mps2_rthz: float = DEFAULT_ACCEL_NOISE


def _sigma3(v, node, key, path, default):
    if key not in node:
        return tuple(default)
    val = node[key]
    if isinstance(val, list):
        if len(val) != 3:
            v.fail(path, f"must be a positive number or a list of 3 (north, east, down), got a list of {len(val)}",
                   v.line_of(node, key))
        return tuple(v.number(val, i, f"{path}[{i}]", positive=True) for i in range(3))
    s = v.number(node, key, path, positive=True)
    return (s, s, s)


def parse_sensors(v, node, dt: float, line=None) -> SensorsSpec:
    """Validate the ``sensors:`` section (``v``: :mod:`fwformation.scenario`'s validator)."""
    v.mapping(node, "sensors", ("gnss", "imu", "attitude"), (), line)
    gnss = att = None
    q = DEFAULT_ACCEL_NOISE
    hz = 1.0 / dt
    if "gnss" in node:
        g = v.mapping(node["gnss"], "sensors.gnss", ("rate_hz", "sigma_pos_m", "sigma_vel_mps", "latency_s"), (),
                      v.line_of(node, "gnss"))
        d = GnssSpec()
        rate = v.number(g, "rate_hz", "sensors.gnss.rate_hz", positive=True, lo=MIN_RATE_HZ, default=d.rate_hz)
        if rate > hz * (1 + 1e-9):
            v.fail("sensors.gnss.rate_hz", f"must be at most one fix per control step (1/dt = {hz:g} Hz), got {rate:g}",
                   v.line_of(g, "rate_hz"))
        gnss = GnssSpec(rate, _sigma3(v, g, "sigma_pos_m", "sensors.gnss.sigma_pos_m", d.sigma_pos_m),
                        _sigma3(v, g, "sigma_vel_mps", "sensors.gnss.sigma_vel_mps", d.sigma_vel_mps),
                        v.number(g, "latency_s", "sensors.gnss.latency_s", nonneg=True, default=0.0))
    if "imu" in node:
        i = v.mapping(node["imu"], "sensors.imu", ("accel_noise_mps2_rthz",), (), v.line_of(node, "imu"))
        q = v.number(i, "accel_noise_mps2_rthz", "sensors.imu.accel_noise_mps2_rthz", positive=True, default=q)
    if "attitude" in node:
        a = v.mapping(node["attitude"], "sensors.attitude", ("sigma_deg", "rate_hz"), ("sigma_deg",),
                      v.line_of(node, "attitude"))
        sig = v.number(a, "sigma_deg", "sensors.attitude.sigma_deg", nonneg=True, hi=30.0)
        rate = v.number(a, "rate_hz", "sensors.attitude.rate_hz", positive=True, lo=MIN_RATE_HZ, default=min(10.0, hz))
        if rate > hz * (1 + 1e-9):
            v.fail("sensors.attitude.rate_hz", f"must be at most the control rate (1/dt = {hz:g} Hz), got {rate:g}",
                   v.line_of(a, "rate_hz"))
        att = AttitudeSpec(math.radians(sig), rate)
    return SensorsSpec(gnss, att, q)


# ------------------------------------------------------------ the filter's design
@dataclass
class FilterDesign:
    """The GNSS/INS filter's schedule and gains, shared by every agent.

    Attributes
    ----------
    samples : array (J, 2) int
        Fix ``j``: the step it is taken at, and the step it is fused at.
    gains : array (J, 3, 4)
        Its Kalman gain per axis (N, E, D), row-major 2x2: the correction of
        ``(p, v)`` per unit innovation of ``(p, v)``.
    P_post : array (J, 3, 4)
        The covariance after the fix (at its time of validity), row-major 2x2 per axis.
    P0 : array (3, 4)
        The initial covariance.
    dt_s : float
    q : float
        The accelerometer noise density squared, m^2/s^3.
    """

    samples: np.ndarray
    gains: np.ndarray
    P_post: np.ndarray
    P0: np.ndarray
    dt_s: float
    q: float

    def covariance(self, ks: np.ndarray) -> np.ndarray:
        """The error covariance (len(ks), 3, 2, 2) of the estimate used at steps ``ks`` (after that
        step's fusions): the newest fused fix's ``P_post`` carried to the step by ``F`` and the noise."""
        ks = np.asarray(ks, dtype=np.int64)
        dt, q = self.dt_s, self.q
        fused_at = self.samples[:, 1]
        j = np.searchsorted(fused_at, ks, side="right") - 1  # the newest fix fused at or before k
        P = np.empty((len(ks), 3, 2, 2))
        base = np.broadcast_to(self.P0.reshape(1, 3, 2, 2), (len(ks), 3, 2, 2)).copy()
        s = np.zeros(len(ks), dtype=np.int64)
        has = j >= 0
        base[has] = self.P_post[j[has]].reshape(-1, 3, 2, 2)
        s[has] = self.samples[j[has], 0]
        m = (ks - s).astype(float)
        for a in range(3):
            pp, pv, vv = base[:, a, 0, 0], base[:, a, 0, 1], base[:, a, 1, 1]
            # F^m P F^m' + Q_m, F^m = [[1, m dt], [0, 1]], Q_m from sum_{i=1..m} q dt [i dt, 1]' [i dt, 1]
            P[:, a, 0, 0] = pp + 2 * m * dt * pv + (m * dt) ** 2 * vv + q * dt ** 3 * m * (m + 1) * (2 * m + 1) / 6
            P[:, a, 0, 1] = P[:, a, 1, 0] = pv + m * dt * vv + q * dt ** 2 * m * (m + 1) / 2
            P[:, a, 1, 1] = vv + q * dt * m
        return P

    def position_rms_m(self, ks: np.ndarray) -> float:
        """The RMS of the 3-D position error the filter predicts over the steps ``ks``."""
        P = self.covariance(ks)
        return float(np.sqrt(np.mean(P[:, :, 0, 0].sum(axis=1))))


def _steps(rate_hz: float, dt: float, K: int, first: int = 0) -> np.ndarray:
    """The control steps of a sampler at ``rate_hz``: sample ``j`` at the first step at or after ``j / rate_hz``."""
    per = 1.0 / (rate_hz * dt)
    j = np.arange(first, int(math.floor(K / per + 1e-6)) + 1)
    s = np.ceil(j * per - 1e-6).astype(np.int64)
    return s[s <= K]


def filter_design(spec: SensorsSpec, dt: float, n_steps: int) -> FilterDesign | None:
    """The fixes' schedule (steps 1..K, fused ``latency`` later) and the Kalman recursion over it.

    Returns None without GNSS.
    """
    g = spec.gnss
    if g is None:
        return None
    K = int(n_steps)
    q = spec.accel_noise_mps2_rthz ** 2
    s = _steps(g.rate_hz, dt, K, first=1)
    d = int(math.ceil(g.latency_s / dt - 1e-6))
    samples = np.stack([s, s + d], axis=1).astype(np.int64)
    J = len(s)
    gains = np.zeros((J, 3, 4))
    post = np.zeros((J, 3, 4))
    P0 = np.zeros((3, 4))
    for a in range(3):
        rp, rv = g.sigma_pos_m[a] ** 2, g.sigma_vel_mps[a] ** 2
        P0[a] = (rp, 0.0, 0.0, rv)
        pp, pv, vv = rp, 0.0, rv
        prev = 0
        for j in range(J):
            m = int(s[j] - prev)
            prev = int(s[j])
            # predict over m steps (see FilterDesign.covariance)
            pp, pv, vv = (pp + 2 * m * dt * pv + (m * dt) ** 2 * vv + q * dt ** 3 * m * (m + 1) * (2 * m + 1) / 6,
                          pv + m * dt * vv + q * dt ** 2 * m * (m + 1) / 2,
                          vv + q * dt * m)
            # K = P (P + R)^-1, H = I
            a11, a12, a22 = pp + rp, pv, vv + rv
            det = a11 * a22 - a12 * a12
            i11, i12, i22 = a22 / det, -a12 / det, a11 / det
            k11, k12 = pp * i11 + pv * i12, pp * i12 + pv * i22
            k21, k22 = pv * i11 + vv * i12, pv * i12 + vv * i22
            gains[j, a] = (k11, k12, k21, k22)
            # P <- (I - K) P
            pp, pv, vv = ((1 - k11) * pp - k12 * pv, (1 - k11) * pv - k12 * vv, -k21 * pv + (1 - k22) * vv)
            post[j, a] = (pp, pv, pv, vv)
    return FilterDesign(samples, gains, post, P0, float(dt), q)
