"""The leader's reference through the air mass: ``backend.leader_air`` (``auto``, ``vertical``, ``none``).

The root of the formation follows the scenario's reference (``g_ref``, integrated from
``xi_ref``). Over the ground that reference is fixed; in turbulence the air the whole formation
flies in rises and sinks by metres per second for tens of seconds, and a root that holds the
reference against it spends its power on the air's motion: on an airframe with a small power
margin it sits at full throttle, and its followers, which need more than it does on the outside
of a turn or below it, have none left (``tools/trace_case.py``; docs/flight_control.md).

With ``vertical`` (and ``auto``, the default, in the coherent turbulence field; chosen by
``tools/robustness.py`` and ``tools/weather_report.py``: docs/flight_control.md) the reference rides the air's vertical motion, as a lead pilot does who flies attitude and power
rather than a height. Every control step

    u = lowpass(w_d - W_d) - d / T,

``w_d`` the vertical wind at the root (NED, down +; what its air data give: inertial less air
velocity), ``W_d`` the scenario's steady vertical wind (a steady up- or downdraft is part of the
reference the scenario describes), the low-pass's time constant ``leader_air_filter_s`` (the
air's slow motion is what costs power), ``d`` the accumulated offset and ``T``
``leader_air_recovery_s`` (``None``: no recovery, the offset is the integral of the gusts), paused
with ``leader_air_recovery: spare_power`` (the default) while the root's throttle is held at the
stop the decay would push against (full throttle for a climb back, idle for a descent back; the
saturation low-passed over :data:`SATURATED_TAU_S` scales ``d / T`` by one minus it), or with
``formation_power`` while any aircraft's is (:func:`recovery_throttle`; every throttle read directly,
with no link model between the aircraft and the reference: an ideal of a wingman's call). The
motion is fed to the root's formation law as a velocity of its reference, the twist
``xi_ref + (0, R_ref^T (0, 0, u))``, which the reference's own integration then moves it by: the
root is commanded onto the path the air carries it on, not only pulled there by its position
error. ``auto`` is ``none`` in JSBSim's own turbulence (``turbulence_field: jsbsim``), where every aircraft
has a gust history of its own: the root's air is not its followers'. It acts only in turbulence (calm air and a steady wind have nothing to ride: those runs
stay bit for bit what they were) and on a flown root.

The followers are unchanged: their slots are relative to their parents, and the air they fly in
is nearly the root's (``docs/atmosphere.md``: the coherent field's correlation at 15-40 m).

One implementation for the generic loop and the JSBSim fast lane (:func:`air_twist`, compiled),
so a run is bit-identical in both.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from fwformation import _kernel_cache  # noqa: F401  - before any @njit: one cache stamp for every kernel file

__all__ = ["AUTO_SEVERITIES", "WIND_D_COLUMN", "THROTTLE_COLUMN", "N_PAR", "N_ST", "LeaderAir", "air_twist", "air_frame", "air_advance", "recovery_throttle"]

#: the turbulence ``auto`` rides in (the coherent field only)
AUTO_SEVERITIES = ("light", "moderate")
#: the extras column the root's vertical wind is read from (the JSBSim backend's ``wind_d``, m/s, down +)
WIND_D_COLUMN = "wind_d"
#: the extras column of the commanded throttle (norm, 0-1), read by the spare-power recovery (:func:`recovery_throttle`)
THROTTLE_COLUMN = "cmd_throttle"
#: the throttle (norm) at or beyond which it is held at a stop: full, idle
THROTTLE_STOPS = (0.98, 0.02)
#: the low-pass (s) of the throttle's saturation that pauses the recovery (as the energy loop's conflict)
SATURATED_TAU_S = 1.0

# par: [on, steady vertical wind W_d (m/s), 1 / recovery time (1/s, 0: none), dt (s), the extras column of w_d,
#       the low-pass's coefficient dt / (tau + dt) (1: none), tilt the controller's reference (1) or not (0),
#       recover with the root's spare power (1), the formation's (2) or always (0), the extras column of the throttle,
#       the throttle saturation's low-pass coefficient]
# st:  [offset d (m, down +), this step's u (m/s), largest |d| so far (m), the low-passed gust (m/s), started,
#       the last tilt (rad), the tilt started, the low-passed throttle saturation (+1 full, -1 idle)]
N_PAR, N_ST = 10, 8


@njit(cache=True, error_model="numpy")
def air_twist(par, st, g_ref, xi_row, w_d, thr, out):
    """This step's reference twist for the root: ``xi_row`` plus the air's vertical motion, into ``out`` (6,).

    ``g_ref`` (4, 4) the reference now, ``w_d`` the vertical wind at the root (m/s, down +), ``thr``
    the throttle the pause reads (norm, :func:`recovery_throttle`; read only with ``par[7]`` not 0).
    ``st[1]`` keeps the step's vertical velocity ``u`` for :func:`air_advance`.
    """
    gust = w_d - par[1]
    if st[4] == 0.0:
        st[3], st[4] = gust, 1.0
    st[3] += par[5] * (gust - st[3])
    rec = par[2] * st[0]
    if par[7] != 0.0:
        # the recovery with spare power only: not up while the throttle read is held at full, not down while at idle
        sat = 1.0 if thr >= THROTTLE_STOPS[0] else (-1.0 if thr <= THROTTLE_STOPS[1] else 0.0)
        st[7] += par[9] * (sat - st[7])
        if rec > 0.0:
            rec *= 1.0 - max(st[7], 0.0)
        else:
            rec *= 1.0 - max(-st[7], 0.0)
    u = st[3] - rec
    st[1] = u
    for c in range(6):
        out[c] = xi_row[c]
    # the world velocity (0, 0, u) in the reference's body axes: row 2 of its rotation times u
    out[3] += g_ref[2, 0] * u
    out[4] += g_ref[2, 1] * u
    out[5] += g_ref[2, 2] * u


@njit(cache=True, error_model="numpy")
def recovery_throttle(par, ex, root):
    """The throttle :func:`air_twist`'s pause reads, from the extras ``ex`` (one row an aircraft): 0.5 (no pause)
    without the spare-power recovery (``par[7]`` 0), the root's own (1), or the formation's (2): full if any
    aircraft's throttle is at full, else idle if any is at idle, else 0.5."""
    if par[7] == 0.0:
        return 0.5
    c = int(par[8])
    if par[7] == 1.0:
        return ex[root, c]
    hi, lo = ex[0, c], ex[0, c]
    for i in range(1, ex.shape[0]):
        hi, lo = max(hi, ex[i, c]), min(lo, ex[i, c])
    if hi >= THROTTLE_STOPS[0]:
        return 1.0
    if lo <= THROTTLE_STOPS[1]:
        return 0.0
    return 0.5


@njit(cache=True, error_model="numpy")
def air_frame(par, st, g_ref, xi, g_out, xi_out):
    """The reference the root's formation law is given: ``g_ref`` pitched onto the air twist ``xi``'s velocity.

    The reference's body x is its velocity; riding the air it flies along ``v = xi[3:6]``, which
    :func:`air_twist` tilted out of that axis. Handed over as it is, the law's attitude feedback
    would hold the root's path along the old axis against the velocity demand (which only ``ka``
    turns into a path angle). So the law is given the reference rotated about its body y by
    ``theta = -atan2(v_z, v_x)`` (``g_out = g_ref Ry(theta)``, the position the same), and the twist
    in that frame, ``(Ry^T omega + theta_dot e2, Ry^T v)`` (``theta_dot`` the step's finite
    difference). Without the tilt (``par[6]`` 0) ``g_out, xi_out`` are ``g_ref, xi``.
    """
    th = -np.arctan2(xi[5], xi[3]) if par[6] != 0.0 else 0.0
    if st[6] == 0.0:
        st[5], st[6] = th, 1.0
    thd = (th - st[5]) / par[3]
    st[5] = th
    c, s = np.cos(th), np.sin(th)
    for i in range(3):  # R Ry: columns x' = c x - s z, y' = y, z' = s x + c z
        x, y, z = g_ref[i, 0], g_ref[i, 1], g_ref[i, 2]
        g_out[i, 0], g_out[i, 1], g_out[i, 2], g_out[i, 3] = c * x - s * z, y, s * x + c * z, g_ref[i, 3]
    g_out[3, 0], g_out[3, 1], g_out[3, 2], g_out[3, 3] = 0.0, 0.0, 0.0, 1.0
    for o in (0, 3):  # Ry^T (a, b, d) = (c a - s d, b, s a + c d)
        a, b, d = xi[o], xi[o + 1], xi[o + 2]
        xi_out[o], xi_out[o + 1], xi_out[o + 2] = c * a - s * d, b, s * a + c * d
    xi_out[1] += thd


@njit(cache=True, error_model="numpy")
def air_advance(par, st):
    """The offset after the step (the reference itself moves by its integration of :func:`air_twist`'s twist)."""
    st[0] += par[3] * st[1]
    if abs(st[0]) > st[2]:
        st[2] = abs(st[0])


class LeaderAir:
    """The root's air-mass reference of one run: its parameters, its state and what it did.

    ``column`` is the index of the root's vertical wind in the backend's extras; ``None``: the
    backend reports no wind (the kinematic model, an external autopilot) and nothing moves.
    """

    def __init__(self, scn, extras_names, virtual_root: bool):
        spec = scn.backend
        # only in turbulence: a steady wind has no vertical motion to ride (and calm runs stay bit for bit as they
        # were); "auto" only in the coherent field, where the followers fly in the air the root rides, and up to
        # moderate turbulence (in severe gusts the formation the ride swings stalls its slots at the slow edge)
        env = scn.environment
        mode = spec.leader_air
        if mode == "auto":
            mode = "vertical" if env.turbulence_field == "coherent" and env.turbulence in AUTO_SEVERITIES else "none"
        self.on = (mode == "vertical" and not virtual_root and env.turbulence != "none"
                   and WIND_D_COLUMN in tuple(extras_names))
        self.column = tuple(extras_names).index(WIND_D_COLUMN) if self.on else None
        rec, tau, dt = spec.leader_air_recovery_s, spec.leader_air_filter_s, float(scn.dt_s)
        self.par = np.array([1.0 if self.on else 0.0, float(scn.environment.wind_ned_mps[2]),
                             0.0 if rec is None else 1.0 / float(rec), dt,
                             float(self.column) if self.on else -1.0, dt / (float(tau) + dt),
                             1.0 if spec.leader_air_tilt else 0.0, 0.0, -1.0, dt / (SATURATED_TAU_S + dt)])
        names = tuple(extras_names)
        if self.on and spec.leader_air_recovery in ("spare_power", "formation_power") and THROTTLE_COLUMN in names:
            self.par[7] = 1.0 if spec.leader_air_recovery == "spare_power" else 2.0
            self.par[8] = float(names.index(THROTTLE_COLUMN))
        self.st = np.zeros(N_ST)
        # scratch: the step's reference twist (integrated), the reference and twist the root's law is given
        self.xi, self.g_ctrl, self.xi_ctrl = np.zeros(6), np.zeros((1, 4, 4)), np.zeros(6)

    def frame(self, g_ref, xi_row, extras_values, root: int):
        """The step's ``(reference for the root's law (4, 4), its twist, the twist the reference is integrated
        with)``: ``g_ref, xi_row, xi_row`` when off."""
        if not self.on:
            return g_ref, xi_row, xi_row
        thr = recovery_throttle(self.par, np.asarray(extras_values, dtype=float), root)
        air_twist(self.par, self.st, g_ref, xi_row, float(extras_values[root, self.column]), thr, self.xi)
        air_frame(self.par, self.st, g_ref, self.xi, self.g_ctrl[0], self.xi_ctrl)
        return self.g_ctrl[0], self.xi_ctrl, self.xi

    def advance(self) -> None:
        """After the step's reference integration: the offset (see :func:`air_advance`)."""
        if self.on:
            air_advance(self.par, self.st)

    def info(self) -> dict:
        """What the reference did, for the run's summary (empty when off)."""
        if not self.on:
            return {}
        return {"leader_air": {"mode": "vertical", "offset_d_m": round(float(self.st[0]), 3),
                               "max_abs_offset_m": round(float(self.st[2]), 3)}}
