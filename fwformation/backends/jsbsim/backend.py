"""JSBSim 6-DOF backend: several aircraft in lockstep, one ``FGFDMExec`` each, in one process.

Per control step (the scenario's ``dt``) the backend runs ``k = fdm_hz * dt``
FDM steps; in each it writes every aircraft's surface commands from the inner
loop (:mod:`fwformation.backends.jsbsim.autopilot`, batched over the aircraft), runs every
FDM once, and reads every state back into arrays. Property access goes
through cached ``FGPropertyNode`` objects (``get_node(...).get_double_value``),
never strings in the loop: a mistyped string would silently create a new
property; where :mod:`fwformation.backends.jsbsim.direct_io`'s checks pass, compiled code
reads and writes those same nodes, and with the compiled ``path`` loop
``simulate`` flies the whole run in :mod:`fwformation.backends.jsbsim.lane` (both
bit-identical to the plain path).

Frames. All aircraft share one NED frame about a reference point
(:data:`ORIGIN_LAT_DEG`, :data:`ORIGIN_LON_DEG`, :data:`ORIGIN_ALT_M`; JSBSim's
ground is at sea level, so altitude above ground is ``ORIGIN_ALT_M - z``).
Positions come from each FDM's geodetic position through WGS-84 ECEF
(:mod:`fwformation.geometry.frames`), velocities from ``velocities/v-north|east|down-fps``;
everything outside this module is SI.

The controlled frame is the inner loop's: the flight-path frame (``path``,
x along the inertial velocity, roll integrated from the commanded
``omega_x``) or the body frame (``rate``). What a follower feeds forward as
its parents' twist is ``backend.parent_twist``: ``commanded`` (default) the
parents' commands of the same step, as in the kinematic loop; ``measured``
the twist measured on the aircraft, for the path frame
``(omega_x, R^T (v x a)/|v|^2, |v|, 0, 0)`` with ``a`` a filtered finite
difference of the velocity, for the body frame ``(p, q, r, u, 0, 0)``. The
measured twist carries the parents' inner-loop oscillations down the DAG: on
``paper_5_helix`` the worst second-half RMS slot error is 0.14 m with it and
0.06 m with the commanded one (``tools/inner_loop_report.py``).

Each aircraft starts trimmed straight and level (JSBSim's full trim) at its
initial position, the heading of its initial attitude and the speed of its
slot in the ideal formation at t = 0. ``backend.leader: virtual`` keeps the
root kinematic (the exact reference) and flies only the followers.

Faults end the run (:class:`fwformation.errors.SimulationFault`, naming the
aircraft): a trim failure, a NaN, altitude above ground <= 0, alpha above the
airframe's stall alpha, airspeed above its overspeed limit.
"""

from __future__ import annotations

import functools
import logging
import math

import numpy as np

from fwformation.backends.atmosphere import P_CLAMP as _ATM_CLAMP
from fwformation.backends.atmosphere import build_atmosphere, jsbsim_turbulence_settings
from fwformation.backends.atmosphere import wind_update as _atm_update
from fwformation.backends.jsbsim import layout as _layout
from fwformation.backends.jsbsim.airframe import FT, AirframeError, find_airframe, load_fdm, trim_level
from fwformation.backends.jsbsim.autopilot import PATH_FRAME_LOOPS, Measurement, make_autopilot
from fwformation.backends.jsbsim.energy import reserve_shares
from fwformation.formation.ideal import ideal_formation
from fwformation.geometry.frames import R_to_euler, ecef_to_ned_rotation, euler_to_R, geodetic_to_ecef, ned_to_geodetic
from fwformation.geometry.lie import cross3, se3_exp, se3_from_rp
from fwformation.errors import SimulationFault
from fwformation.sim.types import BackendState, ExtraColumns

try:
    from fwformation.backends.jsbsim import kernels as _fastap
    from fwformation.backends.jsbsim import direct_io as _direct
    from fwformation.formation.kernels import integrate_one as _integrate_one
except ImportError:  # pragma: no cover - numba is a declared dependency
    _fastap = _direct = _integrate_one = None

__all__ = ["JSBSimBackend", "carry_path_frame", "path_frame_update", "ORIGIN_LAT_DEG", "ORIGIN_LON_DEG", "ORIGIN_ALT_M", "check_fdm_rate"]

log = logging.getLogger(__name__)

#: the shared NED frame's origin (PX4 SITL's default home), degrees and metres above sea level
from fwformation.constants import ORIGIN_ALT_M, ORIGIN_LAT_DEG, ORIGIN_LON_DEG  # noqa: E402


# the read-out layout (fwformation.backends.jsbsim.layout); the ground is at sea level, so AGL is the h-sl column
_READ, _WRITE, _WIND_WRITE, _TOTAL_WIND = _layout.READ, _layout.WRITE, _layout.WIND_WRITE, _layout.TOTAL_WIND
_LAT, _LON, _H, _VN, _VE, _VD, _PHI, _THE, _PSI, _P, _Q, _R, _VT, _ALPHA, _BETA, _NZ, _GEAR = range(len(_READ))
_AGL = _H
_ACCEL_TAU_S = 0.05  # low-pass of the finite-difference acceleration

EXTRA_COLUMNS = (
    "body_roll", "body_pitch", "body_yaw", "airspeed_mps", "alpha_rad", "beta_rad", "load_factor",
    "cmd_aileron", "cmd_elevator", "cmd_rudder", "cmd_throttle",
    "wind_n", "wind_e", "wind_d",
)
_EXTRA_INDEX = {name: q for q, name in enumerate(EXTRA_COLUMNS)}
#: the read-out columns the fused kernels need, in fastap.C_V, C_EULER, ... order
_FUSED_COLS = np.array([_VN, _PHI, _P, _ALPHA, _BETA, _NZ, _AGL, _GEAR, _VT], dtype=np.int64)
#: the read-out columns fastap.assemble_state takes, in its argument order
_STATE_COLS = np.array([_LAT, _LON, _H, _VN, _PHI, _P, _VT, _ALPHA, _BETA, _NZ], dtype=np.int64)


def check_fdm_rate(scn) -> int:
    """The number of FDM steps per control step, ``fdm_hz * dt``; ValueError unless whole."""
    k = scn.backend.fdm_hz * scn.dt_s
    if k < 1 - 1e-9 or abs(k - round(k)) > 1e-6:
        raise ValueError(
            f"fdm_hz * dt = {scn.backend.fdm_hz:g} * {scn.dt_s:g} = {k:.6g} must be a whole number >= 1 "
            "(the controller runs every k-th FDM step)"
        )
    return int(round(k))


def _rotate_to(a, b, v):
    """Apply the minimal rotation taking unit vectors a to b to the vectors v (all (M, 3))."""
    axis = cross3(a, b)
    s = np.linalg.norm(axis, axis=-1)
    c = np.sum(a * b, axis=-1)
    k = axis / np.maximum(s, 1e-15)[:, None]
    ang = np.arctan2(s, c)
    cos, sin = np.cos(ang)[:, None], np.sin(ang)[:, None]
    kv = np.sum(k * v, axis=-1, keepdims=True)
    out = v * cos + cross3(k, v) * sin + k * kv * (1 - cos)
    return np.where((s > 1e-15)[:, None], out, v)


def carry_path_frame(R_path, x_new, roll_rad):
    """Carry flight-path frames (M, 3, 3) in place onto new unit velocity directions ``x_new`` (M, 3):
    the minimal rotation from the old x-axis, then a roll of ``roll_rad`` (M,) about the new one."""
    x_old = R_path[..., 0].copy()
    y = _rotate_to(x_old, x_new, R_path[..., 1])
    roll = np.asarray(roll_rad, dtype=float)
    z = cross3(x_new, y)
    y = np.cos(roll)[:, None] * y + np.sin(roll)[:, None] * z
    y -= np.sum(y * x_new, axis=-1, keepdims=True) * x_new
    y /= np.linalg.norm(y, axis=-1, keepdims=True)
    R_path[..., 0], R_path[..., 1], R_path[..., 2] = x_new, y, cross3(x_new, y)
    return R_path


def path_frame_update(v, v_prev, a_est, R_path, wx, h):
    """After an FDM step (numpy reference, in place): the filtered acceleration, and the path frame
    carried by the minimal rotation onto the new velocity ``v`` and rolled by ``wx h``."""
    a_est += (h / (_ACCEL_TAU_S + h)) * ((v - v_prev) / h - a_est)
    x_new = v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)
    carry_path_frame(R_path, x_new, np.asarray(wx) * h)
    v_prev[...] = v


class JSBSimBackend:
    """Fly the agents on JSBSim aircraft (see the module docstring)."""

    name = "jsbsim"

    def __init__(self, origin=(ORIGIN_LAT_DEG, ORIGIN_LON_DEG, ORIGIN_ALT_M), use_compiled: bool = True,
                 direct_io: bool | None = None):
        self.use_compiled = use_compiled
        #: what a run's summary reports about how it ran (``property_io``: ``direct`` | ``bindings``)
        self.info: dict = {}
        self.direct_io = direct_io  # None: when fwformation.backends.jsbsim.direct_io's checks pass (and not disabled)
        self.lat0 = math.radians(origin[0])
        self.lon0 = math.radians(origin[1])
        self.alt0 = float(origin[2])
        self.fdms = []
        self.trims = []
        self._origin_ecef = geodetic_to_ecef(self.lat0, self.lon0, self.alt0)
        self._ecef_to_ned = ecef_to_ned_rotation(self.lat0, self.lon0)
        #: set by simulate with sensors (fwformation.sim.knowledge.Knowledge): the inner loop flies on the estimates
        self.knowledge = None

    # ------------------------------------------------------------ set-up
    def controller_scenario(self, scn):
        """The scenario the formation controller is built from on this backend.

        Every flown agent's saturation limits narrowed to its airframe's envelope
        (:func:`fwformation.formation.envelope.with_envelope_limits`: speed range,
        turn rate at the bank limit), unless the scenario's own are narrower. An
        unknown airframe leaves the scenario as it is (:meth:`start` then reports it).
        """
        from fwformation.formation.envelope import with_envelope_limits

        virtual = scn.backend.leader == "virtual"
        try:
            frames = [None if (virtual and k == scn.dag.root) else find_airframe(a.aircraft or scn.backend.aircraft)
                      for k, a in enumerate(scn.agents)]
        except AirframeError:
            return scn
        return with_envelope_limits(scn, lambda k: frames[k].limits if frames[k] is not None else None)

    def start(self, scn, g0):
        """Load one JSBSim FDM per flown aircraft at the initial configurations and trim it.

        Parameters
        ----------
        scn : Scenario
            The validated scenario (``backend``: airframes, ``fdm_hz``, inner loop, leader; ``environment``).
        g0 : array, shape (N, 4, 4)
            Initial configurations in SE(3), NED world, FRD body, m.

        Returns
        -------
        BackendState
            The state after trim: configurations (N, 4, 4), body twists (N, 6) ordered (omega rad/s, v m/s),
            and the extra columns (airspeed, body attitude, surfaces, ...).

        Raises
        ------
        SimulationFault
            When ``fdm_hz`` does not fit ``dt``, an airframe cannot be loaded or trimmed, the terrain is
            above the aircraft, JSBSim lacks a property, or the direct property I/O was required and is
            not available.
        """
        try:
            self.k = check_fdm_rate(scn)
        except ValueError as exc:
            raise SimulationFault(f"backend.fdm_hz: {exc}") from None
        spec, env = scn.backend, scn.environment
        self.scn = scn
        self.dt = scn.dt_s
        self.h = 1.0 / spec.fdm_hz
        n = scn.dag.n
        self.n = n
        self.kind = spec.inner_loop
        #: the controlled frame is the flight-path frame (``path`` and ``energy``), else the body frame
        self.path_frame = self.kind in PATH_FRAME_LOOPS
        self.virtual = spec.leader == "virtual"
        self.flown = [i for i in range(n) if not (self.virtual and i == scn.dag.root)]
        self.g_virtual = np.array(g0[scn.dag.root], dtype=float)
        _, xi_ideal, _, _ = ideal_formation(scn, scn.reference.twist(0.0))
        self.atm = build_atmosphere(scn)  # one atmosphere for every aircraft (fwformation.backends.atmosphere)
        gains, limits, trims = [], [], {"roll": [], "pitch": [], "yaw": [], "throttle": []}
        self.airframes = []
        self.nodes_r, self.nodes_w, self.nodes_wind, self.nodes_tw = [], [], [], []
        for i in self.flown:
            aid = scn.agents[i].id
            name = scn.agents[i].aircraft or spec.aircraft
            try:
                af = find_airframe(name)
                fdm = load_fdm(af, self.h)
            except AirframeError as exc:
                raise SimulationFault(f"{aid}: {exc}", aid) from None
            lat, lon, h_sl = ned_to_geodetic(g0[i, :3, 3], self.lat0, self.lon0, self.alt0)
            heading = R_to_euler(g0[i, :3, :3])[2]
            speed = float(xi_ideal[i, 3])
            wind = self.atm.start_wind(g0[i, :3, 3])  # trimmed in the air around it at t = 0 (gust included)
            course = np.array([math.cos(heading), math.sin(heading), 0.0])
            air = speed * course - wind
            air[2] = 0.0  # level in the air; a vertical wind carries it up or down (trim_level)
            airspeed = float(np.linalg.norm(air))
            air_heading = math.degrees(math.atan2(air[1], air[0])) % 360.0
            after_ic = af.data["engine_start_after_ic"]  # some stock piston models trim only so
            if af.data["engine_start"] and not after_ic:
                fdm["propulsion/set-running"] = -1  # piston engines must run before the trim
            try:
                tp = trim_level(fdm, airspeed, h_sl, air_heading, math.degrees(lat), math.degrees(lon),
                                prespin=af.data["prespin_propeller"], wind_ned_mps=wind, start_engines=after_ic)
            except Exception as exc:  # jsbsim.TrimFailureError and friends
                raise SimulationFault(
                    f"trim failed for {aid} ({name}): straight and level at {airspeed:.1f} m/s airspeed, "
                    f"{h_sl:.0f} m, heading {air_heading:.0f} deg: {exc}", aid) from None
            if env.turbulence_field == "jsbsim":  # JSBSim's own turbulence, per aircraft, seeded (incoherent)
                for prop, val in jsbsim_turbulence_settings(env, scn.seed, i).items():
                    fdm[prop] = val
            if abs(fdm[_layout.TERRAIN]) > 1e-3:  # the AGL column is h-sl (fwformation.backends.jsbsim.layout)
                raise SimulationFault(f"{aid} ({name}): terrain elevation {fdm[_layout.TERRAIN]:g} ft: only "
                                      "JSBSim's default ground at sea level is supported", aid)
            pm = fdm.get_property_manager()
            self.nodes_r.append([pm.get_node(p, False) for p in _READ])
            self.nodes_w.append([pm.get_node(p, False) for p in _WRITE])
            self.nodes_wind.append([pm.get_node(p, False) for p in _WIND_WRITE])
            self.nodes_tw.append([pm.get_node(p, False) for p in _TOTAL_WIND])
            nodes = self.nodes_r[-1] + self.nodes_w[-1] + self.nodes_wind[-1] + self.nodes_tw[-1]
            if any(nd is None for nd in nodes):
                missing = [p for p, nd in zip(_READ + _WRITE + _WIND_WRITE + _TOTAL_WIND, nodes) if nd is None]
                raise SimulationFault(f"{aid} ({name}): JSBSim has no property {missing[0]!r}", aid)
            self.fdms.append(fdm)
            self.trims.append(tp)
            self.airframes.append(af)
            gains.append(af.gains)
            limits.append(af.limits)
            trims["roll"].append(tp["roll_trim_norm"])
            trims["pitch"].append(tp["pitch_trim_norm"])
            trims["yaw"].append(tp["yaw_trim_norm"])
            trims["throttle"].append(tp["throttle"])
            trims.setdefault("airspeed", []).append(airspeed)  # the energy loop's trim-throttle schedule starts here
        m = len(self.flown)
        self.m = m
        self._getters = [[nd.get_double_value for nd in nodes] for nodes in self.nodes_r]
        self._setters = [[nd.set_double_value for nd in nodes] for nodes in self.nodes_w]
        self._wind_setters = [[nd.set_double_value for nd in nodes] for nodes in self.nodes_wind]
        self._runs = [fdm.run for fdm in self.fdms]
        self._direct = self._open_direct_io()
        try:
            self.autopilot = make_autopilot(self.kind, gains, limits, trims, self.h, [af.data for af in self.airframes])
        except KeyError as exc:  # a gain the energy loop needs and the airframe does not give
            raise SimulationFault(f"{self.airframes[0].name}: {exc.args[0]}") from None
        if self.kind == "energy":  # each aircraft's share of the power reserve: its place in the DAG
            self.autopilot.set_reserve_share(reserve_shares(scn.dag.parents)[self.flown])
        self.alpha_stall = np.array([af.limits["alpha_stall_rad"] for af in self.airframes])
        self.overspeed = np.array([af.limits["overspeed_mps"] for af in self.airframes])
        self.raw = np.zeros((m, len(_READ)))
        self.surf = np.zeros((m, 4))
        self.surf[:, 3] = trims["throttle"]
        # the wind: written every FDM step at each aircraft's position when it varies (turbulence, shear,
        # gradient); else the constant wind set before the trim stays
        self.atm_on = self.atm.varies
        self.atm_par, self.atm_lo, self.atm_hi = self.atm.packed()
        self.atm.set_origin(self.atm_par, self.lat0, self.lon0)
        self.wind_fps = np.zeros((m, 3))  # the wind written, ft/s
        self.fdm_steps = 0
        # what is recorded as the wind each aircraft felt: ours (written every FDM step, or constant), or with
        # JSBSim's own turbulence its total wind, read at each control step
        self.read_total_wind = env.turbulence_field == "jsbsim" and env.turbulence != "none"
        self.wind_rec = np.zeros((m, 3)) if self.read_total_wind else self.wind_fps
        self._read()
        if self.atm_on:
            self._update_wind()
        else:
            for j, i in enumerate(self.flown):
                self.wind_fps[j] = self.atm.mean_wind(g0[i, :3, 3])[0] / FT
        self._read_total_wind()
        self.v_prev = self._v_ned()
        self.a_est = np.zeros((m, 3))
        # the path frame starts on the velocity, with the initial attitude's y-axis made normal to it
        x = self.v_prev / np.linalg.norm(self.v_prev, axis=-1, keepdims=True)
        y0 = np.asarray(g0[self.flown, :3, 1], dtype=float)
        y = y0 - np.sum(y0 * x, axis=-1, keepdims=True) * x
        y /= np.linalg.norm(y, axis=-1, keepdims=True)
        self.R_path = np.stack([x, y, cross3(x, y)], axis=-1)
        # the compiled path loop (same numbers as autopilot.PathAutopilot, tests/equivalence/test_fastap.py)
        self._fast = self.path_frame and _fastap is not None and self.use_compiled
        if self._fast and self.kind == "energy":  # the kernel's own arrays: the wrapper and the kernel share them
            ap = self.autopilot
            self._ap = (ap.gains, ap.lims, ap.trims, ap.integ)
        else:
            self._ap = _fastap.pack_gains(self.autopilot) if self._fast else None
        self.cols_fused = np.append(_FUSED_COLS, _fastap.LOOP_ENERGY if self.kind == "energy" else 0).astype(np.int64) \
            if _fastap is not None else _FUSED_COLS
        # what fwformation.backends.jsbsim.lane needs: the compiled path loop with the compiled property I/O
        self.lane_ready = self._fast and self._direct is not None
        self.cols_state, self.tau_s = _STATE_COLS, _ACCEL_TAU_S
        if self.atm.field is not None:
            log.info("coherent turbulence: %s", self.atm.field.info)
        log.info("JSBSim backend: %d aircraft, %g Hz, %d FDM steps per control step, inner loop %s",
                 m, spec.fdm_hz, self.k, self.kind)
        return self._state(np.asarray(xi_ideal, dtype=float))

    # ----------------------------------------------------------- I/O
    def _open_direct_io(self):
        """(get address, set address, read nodes, write nodes) for compiled property I/O, or None."""
        want = self.direct_io
        self.info["property_io"] = "bindings"
        if want is False or _direct is None or not self.fdms or (want is None and not _direct.enabled()):
            log.info("JSBSim property I/O through the Python bindings (direct I/O turned off)")
            return None
        try:
            dio = _direct.DirectIO(self.fdms[0])
            try:
                rptr, wptr = dio.pointers([r + t for r, t in zip(self.nodes_r, self.nodes_tw)],
                                          [w + v for w, v in zip(self.nodes_w, self.nodes_wind)])
            finally:
                dio.close()
        except _direct.DirectIOUnavailable as exc:
            if want:
                raise SimulationFault(f"direct JSBSim property I/O is not available: {exc}") from None
            log.warning("JSBSim property I/O falls back to the Python bindings (about 2x slower): %s", exc)
            return None
        self.info["property_io"] = "direct"
        nw, nr = len(_WRITE), len(_READ)
        self.wptr_wind = np.ascontiguousarray(wptr[:, nw:])
        self.tw_ptr = np.ascontiguousarray(rptr[:, nr:])
        return dio.get_fn, dio.set_fn, np.ascontiguousarray(rptr[:, :nr]), np.ascontiguousarray(wptr[:, :nw])

    def _read_total_wind(self):
        """JSBSim's total wind of the step just flown into ``wind_rec`` (ft/s), with its own turbulence."""
        if not self.read_total_wind:
            return
        if self._direct is not None:
            _direct.read_nodes(self._direct[0], self.tw_ptr, self.wind_rec)
            return
        self.wind_rec[:] = [[nd.get_double_value() for nd in nodes] for nodes in self.nodes_tw]

    def _update_wind(self):
        """The wind at every aircraft now (after ``fdm_steps`` FDM steps), written for the next step."""
        _atm_update(self.atm_par, self.atm_lo, self.atm_hi, self.raw, _LAT, _LON, _H, self._origin_ecef,
                    self._ecef_to_ned, self.fdm_steps * self.h, self.wind_fps)
        if self._direct is not None:
            _direct.write_nodes(self._direct[1], self.wptr_wind, self.wind_fps)
            return
        for (sn, se, sd), w in zip(self._wind_setters, self.wind_fps.tolist()):
            sn(w[0])
            se(w[1])
            sd(w[2])

    def _read(self):
        if self._direct is not None:
            _direct.read_nodes(self._direct[0], self._direct[2], self.raw)
            return
        # one list per aircraft from the bound getters (cheaper than item assignment per value)
        self.raw[:] = [[get() for get in getters] for getters in self._getters]

    def _write_and_run(self):
        if self._direct is not None:
            _direct.write_nodes(self._direct[1], self._direct[3], self.surf)
            for run in self._runs:
                run()
            return
        for (sa, se, sr, st), s, run in zip(self._setters, self.surf.tolist(), self._runs):
            sa(s[0])
            se(s[1])
            sr(s[2])
            st(s[3])
            run()

    def _v_ned(self):
        return self.raw[:, _VN:_VD + 1] * FT

    def _R_body(self):
        return euler_to_R(self.raw[:, _PHI], self.raw[:, _THE], self.raw[:, _PSI])

    def _positions(self):
        ecef = geodetic_to_ecef(self.raw[:, _LAT], self.raw[:, _LON], self.raw[:, _H] * FT)
        return (ecef - self._origin_ecef) @ self._ecef_to_ned.T

    def _measurement(self, R_body, raw=None):
        r = self.raw if raw is None else raw
        return Measurement(
            v_ned=r[:, _VN:_VD + 1] * FT, a_ned=self.a_est, R_body=R_body, pqr=r[:, _P:_R + 1],
            airspeed=r[:, _VT] * FT, alpha=r[:, _ALPHA], beta=r[:, _BETA], nz=r[:, _NZ], altitude_m=r[:, _H] * FT,
        )

    # ----------------------------------------------------------- stepping
    def _inner_loop_view(self):
        """``(raw, R_path)`` as the inner loop reads them: the true ones, or with sensors
        (:mod:`fwformation.config.sensors`) the aircraft's estimates (the same kernel as the fast lane's)."""
        kn = self.knowledge
        if kn is None or kn.sensors is None:
            return self.raw, self.R_path
        from fwformation.sim.knowledge import inner_loop_inputs

        if getattr(self, "_raw_m", None) is None:
            self._raw_m, self._Rp_m = np.zeros_like(self.raw), np.zeros_like(self.R_path)
            self._flown_arr = np.array(self.flown, dtype=np.int64)
        inner_loop_inputs(self.raw, self.R_path, _VN, _PHI, self._flown_arr, kn.arrays(), self._raw_m, self._Rp_m)
        return self._raw_m, self._Rp_m

    def step(self, commands):
        """Fly one control step: the inner loop and ``fdm_hz * dt`` FDM steps per aircraft.

        Parameters
        ----------
        commands : array, shape (N, 6)
            The controller's commands per agent: body rates (rad/s, FRD, of the controlled frame: the
            flight path for ``path``/``energy``, the body for ``rate``) and the speed (m/s) in column 3.

        Returns
        -------
        BackendState
            The new configurations, twists and extra columns (as :meth:`start`).

        Raises
        ------
        SimulationFault
            On a non-finite state, ground contact, the stall or overspeed limits (naming the agent).
        """
        commands = np.asarray(commands, dtype=float)
        cmd = commands[self.flown]
        h = self.h
        if self._fast and self._direct is not None:
            self._step_direct(cmd)
            self._read_total_wind()
            self._advance_virtual(commands)
            return self._state(commands)
        wx = np.ascontiguousarray(cmd[:, 0])
        for _ in range(self.k):
            raw, R_path = self._inner_loop_view()
            if self._fast:
                _fastap.inner_loop(raw, self.cols_fused, self.a_est, R_path, cmd, *self._ap, h, self.surf)
            else:
                R_body = euler_to_R(raw[:, _PHI], raw[:, _THE], raw[:, _PSI])
                frame = R_path if self.path_frame else R_body
                sc, _diag = self.autopilot.update(self._measurement(R_body, raw), frame, cmd[:, :3], cmd[:, 3])
                self.surf[:, 0], self.surf[:, 1], self.surf[:, 2], self.surf[:, 3] = sc.aileron, sc.elevator, sc.rudder, sc.throttle
            self._write_and_run()
            self.fdm_steps += 1
            self._read()
            if self.atm_on:
                self._update_wind()
            if self._fast:
                _fastap.path_frame_update(self.raw, _VN, self.v_prev, self.a_est, self.R_path, wx, h, _ACCEL_TAU_S)
            else:
                path_frame_update(self._v_ned(), self.v_prev, self.a_est, self.R_path, cmd[:, 0], h)
            self._check_faults()
        self._read_total_wind()
        self._advance_virtual(commands)
        return self._state(commands)

    def _advance_virtual(self, commands):
        """A virtual root flies its command kinematically (compiled: the closed form fastlane uses too)."""
        if self.virtual:
            r = self.scn.dag.root
            if self._fast:
                self.g_virtual = _integrate_one(self.g_virtual, commands[r], self.dt)
            else:
                self.g_virtual = self.g_virtual @ se3_exp(self.dt * commands[r])

    def _step_direct(self, cmd):
        """The k FDM steps of one control step with the path loop and the property I/O compiled:
        per FDM step one compiled call and the FDMs' ``run()`` (fastap.direct_after_run)."""
        get_fn, set_fn, rptr, wptr = self._direct
        gains, lims, trims, integ = self._ap
        raw, surf, a_est, R_path, h = self.raw, self.surf, self.a_est, self.R_path, self.h
        sensing = self.knowledge is not None and self.knowledge.sensors is not None
        ra, rp = self._inner_loop_view()
        _fastap.direct_autopilot_write(set_fn, wptr, ra, self.cols_fused, a_est, rp, cmd, gains, lims, trims,
                                       integ, h, surf)
        runs = self._runs
        last = self.k - 1
        for s in range(self.k):
            for run in runs:
                run()
            self.fdm_steps += 1
            if _fastap.direct_after_run(get_fn, set_fn, rptr, wptr, raw, self.cols_fused, self.v_prev, a_est, R_path, h,
                                        _ACCEL_TAU_S, self.alpha_stall, self.overspeed, cmd, gains, lims, trims,
                                        integ, surf, s < last and not sensing):
                self._check_faults()  # the numpy checks say what and who
            if self.atm_on:
                self._update_wind()
            if sensing and s < last:  # the next FDM step's inner loop on the estimates
                ra, rp = self._inner_loop_view()
                _fastap.direct_autopilot_write(set_fn, wptr, ra, self.cols_fused, a_est, rp, cmd, gains, lims, trims,
                                               integ, h, surf)

    def _check_faults(self):
        code = 0
        if self._fast:
            code = _fastap.fault_scan(self.raw, _AGL, _GEAR, _ALPHA, _VT, self.alpha_stall, self.overspeed)[0]
            if code == 0:
                return  # the compiled scan found nothing; the numpy checks below say what and who
        r = self.raw
        ids = [self.scn.agents[i].id for i in self.flown]
        bad = ~np.all(np.isfinite(r), axis=1)
        if bad.any():
            j = int(np.argmax(bad))
            raise SimulationFault("the JSBSim state is not finite (NaN)", ids[j])
        agl = r[:, _AGL] * FT
        touch = (agl <= 0.0) | (r[:, _GEAR] != 0.0)  # the contact points carry load: it is on the ground
        if np.any(touch):
            j = int(np.argmax(touch))
            raise SimulationFault(f"hit the ground (ground contact, altitude above ground {agl[j]:.1f} m)", ids[j])
        over = r[:, _ALPHA] > self.alpha_stall
        if over.any():
            j = int(np.argmax(over))
            raise SimulationFault(
                f"stalled: alpha = {math.degrees(r[j, _ALPHA]):.1f} deg above the stall alpha "
                f"{math.degrees(self.alpha_stall[j]):.1f} deg", ids[j])
        va = r[:, _VT] * FT
        fast = va > self.overspeed
        if fast.any():
            j = int(np.argmax(fast))
            raise SimulationFault(f"overspeed: airspeed {va[j]:.1f} m/s above {self.overspeed[j]:.1f} m/s", ids[j])
        if code:  # pragma: no cover - the two scans test the same conditions
            raise SimulationFault(f"the compiled fault scan reported fault {code} that the numpy checks do not see")

    def _state(self, commands):
        if self._fast:
            return self._state_compiled(commands)
        n = self.n
        g = np.zeros((n, 4, 4))
        xi = np.zeros((n, 6))
        extras = {c: np.full(n, np.nan) for c in EXTRA_COLUMNS}
        pos = self._positions()
        R_body = self._R_body()
        v = self._v_ned()
        speed = np.linalg.norm(v, axis=-1)
        f = self.flown
        if self.path_frame:
            g[f] = se3_from_rp(self.R_path, pos)
            w_perp = cross3(v, self.a_est) / np.maximum(speed, 1e-6)[:, None] ** 2
            w_body = np.einsum("mji,mj->mi", self.R_path, w_perp)
            xi[f, 0] = commands[f, 0]
            xi[f, 1:3] = w_body[:, 1:]
            xi[f, 3] = speed
        else:
            g[f] = se3_from_rp(R_body, pos)
            xi[f, :3] = self.raw[:, _P:_R + 1]
            xi[f, 3] = np.einsum("mi,mi->m", R_body[..., 0], v)
        if self.virtual:
            r = self.scn.dag.root
            g[r] = self.g_virtual
            xi[r] = commands[r]
        r = self.raw
        for c, val in zip(EXTRA_COLUMNS, (
            r[:, _PHI], r[:, _THE], (r[:, _PSI] + np.pi) % (2 * np.pi) - np.pi, r[:, _VT] * FT, r[:, _ALPHA], r[:, _BETA], r[:, _NZ],
            self.surf[:, 0], self.surf[:, 1], self.surf[:, 2], self.surf[:, 3],
            self.wind_rec[:, 0] * FT, self.wind_rec[:, 1] * FT, self.wind_rec[:, 2] * FT,
        )):
            extras[c][f] = val
        if self.scn.backend.parent_twist == "commanded":
            xi = None  # the controller passes on each parent's command of this step
        return BackendState(g, xi, extras)

    def _state_compiled(self, commands):
        m, n, f = self.m, self.n, self.flown
        g = np.empty((m, 4, 4))
        xi = np.empty((m, 6))
        ex = np.empty((m, len(EXTRA_COLUMNS)))
        wx = commands[:, 0].copy() if m == n else commands[f, 0]
        _fastap.assemble_state(self.raw, _LAT, _LON, _H, _VN, _PHI, _P, _VT, _ALPHA, _BETA, _NZ, self.wind_rec,
                               self.R_path, self.a_est, wx, self.surf,
                               self._origin_ecef, self._ecef_to_ned, self.path_frame, g, xi, ex)
        if m != n:  # a virtual root: scatter the aircraft among the agents
            g_all = np.zeros((n, 4, 4))
            xi_all = np.zeros((n, 6))
            ex_all = np.full((n, len(EXTRA_COLUMNS)), np.nan)
            g_all[f], xi_all[f], ex_all[f] = g, xi, ex
            r = self.scn.dag.root
            g_all[r] = self.g_virtual
            xi_all[r] = commands[r]
            g, xi, ex = g_all, xi_all, ex_all
        if self.scn.backend.parent_twist == "commanded":
            xi = None
        return BackendState(g, xi, ExtraColumns(EXTRA_COLUMNS, ex, _EXTRA_INDEX))

    def close(self):
        """Release the FDMs and the property handles; warns (logging) if the coherent-turbulence sampler clamped any sample. Idempotent, raises nothing."""
        clamped = int(self.atm_par[_ATM_CLAMP]) if getattr(self, "atm_par", None) is not None else 0
        if clamped:
            log.warning("coherent turbulence: %d wind samples fell outside the field's low-band grid (held at its "
                        "boundary): the aircraft left the region the reference path predicted", clamped)
        self.fdms = []
        self.nodes_r, self.nodes_w, self.nodes_wind, self.nodes_tw = [], [], [], []
        self._getters, self._setters, self._runs = [], [], []
        self._direct = None
        self.lane_ready = False

    def fast_lane(self, ctrl, state):
        """The whole run in one compiled call per FDM step, or None where it cannot be.

        Offered when this backend runs the compiled ``path`` loop with direct property I/O
        (``lane_ready``), its extras come as one block and ``ctrl`` is a compiled controller. The
        runner returned, ``run(g_ref, tables_at, rec, progress, flush=, flush_every=, last_step=, counters=) -> (rows, error)``, is
        :func:`fwformation.backends.jsbsim.lane.run_lane` bound to this backend and controller;
        its recordings are bit-identical to the generic loop's.
        """
        if not (self.lane_ready and isinstance(state.extras, ExtraColumns) and getattr(ctrl, "compiled", False)):
            return None
        from fwformation.backends.jsbsim.lane import run_lane

        return functools.partial(run_lane, self, ctrl, state)
