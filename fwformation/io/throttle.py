"""The MAVLink streamer's airspeed-to-throttle loop (trim feed-forward, PI, climb feed-forward).

The PI law itself is :func:`fwformation.sim.pi.pi_step`, the one the JSBSim inner loops use.
"""

from __future__ import annotations

import numpy as np

from fwformation.sim.pi import pi_step

__all__ = ["ThrottleLoop", "trim_table"]


def trim_table(airframe_data: dict):
    """The straight-and-level trim table of an airframe's data, sorted by airspeed.

    Parameters
    ----------
    airframe_data : dict
        The airframe's YAML data (or a SITL's, :func:`fwformation.backends.sitl.throttle_data`);
        its ``trims`` list of ``{airspeed_mps, throttle}`` is read.

    Returns
    -------
    (v_mps, throttle) : (ndarray, ndarray), shape (K,) each
        Airspeeds (m/s, increasing) and their trim throttles (0..1); ``([20.0], [0.3])`` when the
        data has no trims.
    """
    rows = sorted((float(r["airspeed_mps"]), float(r["throttle"])) for r in airframe_data.get("trims", []))
    if not rows:
        return np.array([20.0]), np.array([0.3])
    return np.array([r[0] for r in rows]), np.array([r[1] for r in rows])


class ThrottleLoop:
    """Airspeed to throttle: trim table feed-forward, PI, climb feed-forward.

    ``thrust = trim(v_cmd) + thr_kp e + thr_ki int(e) + thr_climb_ff sin(gamma)``,
    ``e = v_cmd - v`` (m/s), clipped to 0..1 with clamping anti-windup; the
    trim throttle is interpolated in the straight-and-level trim table and the
    gains are the airframe's (its YAML ``autopilot:``) -- for a SITL fleet,
    a table and gains built from the autopilot's own parameters
    (:func:`fwformation.backends.sitl.throttle_data`).

    Parameters
    ----------
    airframe_data : dict
        The airframe's data: ``autopilot:`` gains ``thr_kp`` (1 per m/s, default 0.4), ``thr_ki``
        (1 per m, default 0.15), ``thr_climb_ff`` (default 1.5) and the ``trims`` table
        (:func:`trim_table`).
    """

    def __init__(self, airframe_data: dict):
        gains = airframe_data.get("autopilot", {})
        self.kp = float(gains.get("thr_kp", 0.4))
        self.ki = float(gains.get("thr_ki", 0.15))
        self.kff = float(gains.get("thr_climb_ff", 1.5))
        self.v_tab, self.thr_tab = trim_table(airframe_data)
        self.i = 0.0

    def update(self, v_cmd: float, v: float, climb_sin: float, dt: float) -> float:
        """One step: the throttle 0..1 for commanded and measured speed (m/s), sin(climb angle), dt (s)."""
        e = v_cmd - v
        ff = float(np.interp(v_cmd, self.v_tab, self.thr_tab)) + self.kff * climb_sin
        u, self.i = pi_step(float(e), float(self.i), self.kp, self.ki, float(dt), 0.0, 1.0, float(ff))
        return u
