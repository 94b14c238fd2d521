"""The formation across the whole DAG: ideal slots, initial states, feasibility check.

*Ideal formation.* For a root twist ``xi_0`` held fixed, every agent sits at a
configuration ``h_i`` relative to the root that never changes: the root at
``I``; a follower at ``h_i = h_G g_bar_i`` with ``h_G`` the convex combination
of its parents' ``h`` (Definition 2 is left invariant) and ``R_bar_i`` from Theorem 1
for the virtual parent's exact twist ``Ad_{h_G^-1} xi_0``. Each agent then flies
``xi_i = Ad_{h_i^-1} xi_0``, which is nonholonomic by construction. With a
time-varying reference the formation moves: every slot turns with ``R_bar_i(t)``
and, from level 2 on, the virtual parent's twist includes its parents' own slot
rates. That exact P-RTI formation is :func:`fwformation.formation.prti.prti_formation`;
``initial_configurations`` and the check use it whenever the reference is not
constant (the rigid one of :func:`ideal_formation` is exact only at level 1).

*Check.* Per follower: Theorem 2's sufficient bound ``|p_bar| <= c2`` with its
parent's limits (a virtual parent's widened to the speeds and turn rates it
flies), and the exact requirement over the run: the speeds ``|tau(t)|`` and
angular speeds ``|omega_i(t)|`` (the slot's own turn rate included, exactly) of
the ideal formation against the follower's limits; an ``attitude: identity``
slot must satisfy the exact condition for ``R_bar = I`` (``tau_{y,z} = 0``,
``tau_x > 0``) at every sampled time. A scenario is feasible when every exact
requirement holds; Theorem 2 is reported beside it (it is only sufficient, and
across DAG levels it needs ever wider speed ranges).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fwformation.formation.feasibility import feasible_attitude, identity_feasible, max_separation, slot_velocity
from fwformation.geometry.frames import euler_to_R
from fwformation.geometry.lie import adjoint, se3_from_rp, se3_inv, so3_log
from fwformation.formation.topology import agent_group_arrays, convex_combination
from fwformation.formation.prti import prti_formation

__all__ = ["ideal_formation", "ideal_slot_rates", "initial_errors", "initial_configurations", "AgentCheck", "CheckReport", "check_scenario", "sample_times"]


def _mv(M, x):
    return np.einsum("...ij,...j->...i", M, x)


def ideal_formation(scn, xi0):
    """The rigid formation for a fixed root twist.

    Parameters
    ----------
    scn : Scenario
    xi0 : array, shape (..., 6)
        Root body twist(s).

    Returns
    -------
    h : array, shape (..., N, 4, 4)
        Each agent's configuration relative to the root.
    xi : array, shape (..., N, 6)
        Each agent's twist in the formation.
    xi_G : array, shape (..., N, 6)
        Each agent's virtual-parent twist (the root's: the reference).
    R_bar : array, shape (..., N, 3, 3)
    """
    dag = scn.dag
    xi0 = np.asarray(xi0, dtype=float)
    batch = xi0.shape[:-1]
    n = dag.n
    h = np.zeros(batch + (n, 4, 4))
    xi = np.zeros(batch + (n, 6))
    xi_G = np.zeros(batch + (n, 6))
    R_bar = np.zeros(batch + (n, 3, 3))
    h[..., dag.root, :, :] = np.eye(4)
    xi[..., dag.root, :] = xi0
    xi_G[..., dag.root, :] = xi0
    R_bar[..., dag.root, :, :] = np.eye(3)

    form = scn.controller.attitude_form
    for ks, par in dag.groups():
        _, _, lam, pb, phi, ident = agent_group_arrays(scn, ks, par)
        g = len(ks)
        hG = convex_combination(h[..., par, :, :], np.broadcast_to(lam, batch + lam.shape))
        xG = _mv(adjoint(se3_inv(hG)), xi0[..., None, :])
        pbb = np.broadcast_to(pb, batch + (g, 3))
        # a slot that does not move has no feasible attitude; check_scenario reports
        # it, and here it gets a nominal one so the rest of the formation is defined
        still = np.linalg.norm(slot_velocity(xG[..., :3], xG[..., 3:], pbb), axis=-1) < 1e-9
        xs = np.where(still[..., None], np.concatenate([xG[..., :3], xG[..., 3:] + [1.0, 0.0, 0.0]], axis=-1), xG)
        Rb, _ = feasible_attitude(xs[..., :3], xs[..., 3:], pbb, np.broadcast_to(phi, batch + (g,)), form)
        Rb[..., ident, :, :] = np.eye(3)
        gbar = se3_from_rp(Rb, pbb)
        h[..., ks, :, :] = hG @ gbar
        xi[..., ks, :] = _mv(adjoint(se3_inv(gbar)), xG)
        xi_G[..., ks, :] = xG
        R_bar[..., ks, :, :] = Rb
    return h, xi, xi_G, R_bar


#: the third word of the seed of the initial-error draws: other random draws
#: made from the same (seed, agent) use other words and stay independent of these
INITIAL_ERROR_STREAM = 1


def initial_errors(scn) -> tuple[np.ndarray, np.ndarray]:
    """Every agent's initial error: the fixed part plus the seeded Gaussian part.

    Agent ``k`` draws six standard normals from
    ``numpy.random.default_rng([scn.seed, k, INITIAL_ERROR_STREAM])`` (PCG64,
    the same numbers on every platform and process), the first three scaled by
    ``initial_position_sigma_m``, the last three by ``initial_attitude_sigma_rad``;
    agents without a sigma draw nothing.

    Returns
    -------
    position : array, shape (N, 3)
        NED position errors (m).
    attitude : array, shape (N, 3)
        Euler-angle errors ``(phi, theta, psi)`` (rad).
    """
    n = len(scn.agents)
    pos = np.zeros((n, 3))
    att = np.zeros((n, 3))
    for k, a in enumerate(scn.agents):
        pos[k] = a.initial_position_error_m
        att[k] = a.initial_attitude_error_rad
        sp = np.asarray(a.initial_position_sigma_m, dtype=float)
        sa = np.asarray(a.initial_attitude_sigma_rad, dtype=float)
        if np.any(sp > 0) or np.any(sa > 0):
            z = np.random.default_rng([int(scn.seed), k, INITIAL_ERROR_STREAM]).standard_normal(6)
            pos[k] += sp * z[:3]
            att[k] += sa * z[3:]
    return pos, att


def ideal_slot_rates(scn, ks, stride: int = 1) -> np.ndarray:
    """Each slot's angular rate ``(R_bar^T dR_bar/dt)^vee`` in the ideal formation, at steps ``ks``.

    The difference ``log(R_bar(t_a)^T R_bar(t_b)) / (t_b - t_a)`` of the ideal
    formation's slot attitudes (the reference's derivative, seen through
    Theorem 1). With ``stride = 1`` it is the backward difference over one step
    (zero at ``k = 0``); with ``stride = s > 1`` the attitudes are sampled every
    ``s`` steps, the differences taken between samples (second-order accurate at
    their midpoints) and interpolated linearly to each step: ``s`` times less
    work for a rate that is smooth between the reference's segments. Unlike a
    difference of the slots the controller computes from its parents' present
    twists, it carries no feedback: it cannot feed a parent's corrections down
    the DAG.

    Returns
    -------
    array, shape (len(ks), N, 3), rad/s
    """
    ks = np.asarray(ks, dtype=int)
    dt = scn.dt_s
    if stride <= 1:
        _, _, _, R_now = ideal_formation(scn, scn.reference.twist(ks * dt))
        _, _, _, R_prev = ideal_formation(scn, scn.reference.twist(np.maximum(ks - 1, 0) * dt))
        rates = so3_log(np.swapaxes(R_prev, -1, -2) @ R_now) / dt
        rates[ks == 0] = 0.0
        return rates
    knots = np.arange(ks.min() - stride, ks.max() + 2 * stride, stride)
    t_knots = np.maximum(knots, 0) * dt
    _, _, _, R = ideal_formation(scn, scn.reference.twist(t_knots))
    dts = np.diff(t_knots)
    mid_rates = so3_log(np.swapaxes(R[:-1], -1, -2) @ R[1:]) / np.where(dts > 0, dts, 1.0)[:, None, None]
    mid_rates[dts <= 0] = 0.0
    t_mid = 0.5 * (t_knots[:-1] + t_knots[1:])
    t = ks * dt
    out = np.empty((len(ks),) + mid_rates.shape[1:])
    for a in range(mid_rates.shape[1]):
        for c in range(3):
            out[:, a, c] = np.interp(t, t_mid, mid_rates[:, a, c])
    out[ks == 0] = 0.0
    return out


def _formation_at(scn, ts, seg=None):
    """``(h, xi, xi_G, R_bar)`` of the ideal formation at times ``ts``: the rigid one for a constant
    reference, else the exact time-varying one (:func:`fwformation.formation.prti.prti_formation`, whose ``xi``
    includes each slot's own turn rate)."""
    if scn.reference.is_constant(scn.duration_s):
        return ideal_formation(scn, scn.reference.twist(ts))
    F = prti_formation(scn, ts, seg)
    return F.h, F.xi, F.xi_G, F.R_bar


def initial_configurations(scn) -> np.ndarray:
    """Every agent's start: its ideal slot at t = 0, plus its initial error.

    The ideal slot is the rigid formation's for a constant reference twist and
    the exact time-varying formation's otherwise (:mod:`fwformation.formation.prti`, with
    the expressions of the segment in force over the first step).

    Returns
    -------
    array, shape (N, 4, 4)
        NED world configurations. The position error (:func:`initial_errors`,
        seeded by ``scn.seed``) is added in NED; the attitude error
        ``R_err = euler_to_R(error)`` multiplies on the right (a rotation in
        the body frame).
    """
    h = _formation_at(scn, np.zeros(1), scn.reference.segment_index(np.array([0.5 * scn.dt_s])))[0][0]
    g = scn.reference.g0 @ h
    pos, att = initial_errors(scn)
    for k in range(len(scn.agents)):
        g[k, :3, :3] = g[k, :3, :3] @ euler_to_R(*att[k])
        g[k, :3, 3] += pos[k]
    return g


def sample_times(scn, max_samples: int = 4001) -> np.ndarray:
    """The control times ``k dt``, thinned to at most ``max_samples`` (ends included)."""
    n = scn.n_steps
    stride = max(1, int(np.ceil(n / (max_samples - 1))))
    ks = np.arange(0, n + 1, stride)
    if ks[-1] != n:
        ks = np.append(ks, n)
    return ks * scn.dt_s


@dataclass
class AgentCheck:
    """The feasibility figures of one agent (SI units)."""

    id: str
    parents: tuple
    offset_norm_m: float = 0.0
    c2_m: float | None = None  # Theorem 2 bound with the parent's limits; None when it does not apply
    theorem2_note: str = ""
    theorem2_ok: bool | None = None
    v_required_mps: tuple = (0.0, 0.0)  # min, max over the run
    omega_required_radps: float = 0.0  # max over the run, P-RTI rate included
    limits: tuple | None = None  # (alpha, v_lo, v_hi)
    identity_ok: bool | None = None
    problems: list = field(default_factory=list)
    #: margins that hold but are thin (``check --backend jsbsim``: near an envelope edge)
    warnings: list = field(default_factory=list)
    #: the saturation limits the 6-DOF run's controller uses (alpha, v_lo, v_hi), from the airframe's envelope
    envelope_limits: tuple | None = None
    #: the least power margins over the run (m/s; ``check --backend jsbsim``, None without the airframe's tables):
    #: the full-power climb at the slot's airspeed less the slot's climb, the idle descent less its descent
    climb_margin_mps: float | None = None
    descent_margin_mps: float | None = None

    @property
    def feasible(self) -> bool:
        """True when the check found no problem for this agent."""
        return not self.problems


@dataclass
class CheckReport:
    """What ``fwformation check`` reports for a scenario.

    Attributes
    ----------
    scenario : str
        The scenario's name.
    agents : list of AgentCheck
        One per agent, in DAG order.
    rti : bool
        The reference twist is constant: every slot is RTI.
    """
    scenario: str
    agents: list
    rti: bool  # the reference twist is constant: every slot is RTI

    @property
    def feasible(self) -> bool:
        """True when every agent is feasible."""
        return all(a.feasible for a in self.agents)

    def first_problem(self) -> str | None:
        """``agents[k]: ID is infeasible: ...`` for the first infeasible agent, or None."""
        for k, a in enumerate(self.agents):
            if a.problems:
                return f"agents[{k}]: {a.id} is infeasible: {a.problems[0]}"
        return None

    def to_dict(self) -> dict:
        """The report as plain JSON-ready data (``check --json``)."""
        return {
            "scenario": self.scenario,
            "feasible": self.feasible,
            "rti": self.rti,
            "agents": [
                {
                    "id": a.id,
                    "parents": list(a.parents),
                    "offset_norm_m": a.offset_norm_m,
                    "theorem2_c2_m": a.c2_m,
                    "theorem2_ok": a.theorem2_ok,
                    "theorem2_note": a.theorem2_note,
                    "v_required_mps": list(a.v_required_mps),
                    "omega_required_radps": a.omega_required_radps,
                    "limits": list(a.limits) if a.limits else None,
                    "identity_ok": a.identity_ok,
                    "problems": list(a.problems),
                    "warnings": list(a.warnings),
                    "envelope_limits": list(a.envelope_limits) if a.envelope_limits else None,
                    "climb_margin_mps": a.climb_margin_mps,
                    "descent_margin_mps": a.descent_margin_mps,
                    "feasible": a.feasible,
                }
                for a in self.agents
            ],
        }


def check_scenario(scn) -> CheckReport:
    """Nonholonomic and saturation feasibility of every slot over the whole run."""
    ts = sample_times(scn)
    h, xi, xi_G, R_bar = _formation_at(scn, ts)
    dag = scn.dag
    rti = scn.reference.is_constant(scn.duration_s)
    out = []
    for k, a in enumerate(scn.agents):
        ac = AgentCheck(a.id, a.parents)
        lim = scn.limits_of(k)
        ac.limits = (lim.alpha_radps, lim.v_min_mps, lim.v_max_mps) if lim else None
        # required angular speed: R_bar^T omega_G plus the slot's own turn rate (exact, in xi)
        wn = np.linalg.norm(xi[:, k, :3], axis=-1)
        v = xi[:, k, 3]
        ac.v_required_mps = (float(v.min()), float(v.max()))
        ac.omega_required_radps = float(wn.max())
        if k == dag.root:
            if lim:
                _limit_problems(ac, ts, v, wn, lim, "the reference")
            out.append(ac)
            continue
        ac.offset_norm_m = float(np.linalg.norm(a.offset_m))
        tau = slot_velocity(xi_G[:, k, :3], xi_G[:, k, 3:], np.broadcast_to(a.offset_m, (len(ts), 3)))
        tn = np.linalg.norm(tau, axis=-1)
        if np.any(tn < 1e-6):
            i = int(np.argmin(tn))
            ac.problems.append(f"the slot does not move at t = {ts[i]:g} s (omega_G x p_bar + v_G = 0): no attitude is feasible")
        if a.attitude == "identity":
            ok = identity_feasible(xi_G[:, k, :3], np.broadcast_to(a.offset_m, (len(ts), 3)), xi_G[:, k, 3:], tol=1e-6)
            ac.identity_ok = bool(np.all(ok))
            if not ac.identity_ok:
                i = int(np.argmin(ok))
                res = tau[i, 1:]
                how = (f"the slot moves sideways at ({res[0]:.3g}, {res[1]:.3g}) m/s in the parent's y, z"
                       if np.any(np.abs(res) > 1e-6) else f"the slot moves at {tau[i, 0]:.3g} m/s along the parent's x")
                ac.problems.append(f"attitude: identity is not feasible at t = {ts[i]:g} s: {how} (R_bar = I needs "
                                   "tau_y,z = (omega_G x p_bar + v_G)_y,z = 0 and tau_x > 0)")
        # Theorem 2 with the parent's speed range (the union of theirs, when several) and the formation's
        # angular-speed bound, the leader's alpha: in an RTI formation every agent turns at |omega_L|
        # (Theorem 2, part 1), whatever authority its own saturation leaves it; both widened below to what
        # the (virtual) parent flies.
        plims = [scn.limits_of(p) for p in dag.parents[k]]
        root_lim = scn.limits_of(dag.root)
        if lim and root_lim and all(plims):
            alpha_p = root_lim.alpha_radps
            lo_p, hi_p = min(p.v_min_mps for p in plims), max(p.v_max_mps for p in plims)
            # the (virtual) parent as it flies: a virtual parent is no UAV of the formation (Lemma 1's claim
            # fails), its speed can leave its parents' range; and in a P-RTI formation any parent can turn faster
            # than the leader's bound (Theorem 2's part 1 holds only for RTI slots)
            vG = np.linalg.norm(xi_G[:, k, 3:], axis=-1)
            lo_p, hi_p = min(lo_p, float(vG.min())), max(hi_p, float(vG.max()))
            alpha_p = max(alpha_p, float(np.linalg.norm(xi_G[:, k, :3], axis=-1).max()))
            try:
                ac.c2_m = max_separation(alpha_p, (lo_p, hi_p), (lim.v_min_mps, lim.v_max_mps))
                ac.theorem2_ok = ac.offset_norm_m <= ac.c2_m
                if not ac.theorem2_ok:
                    ac.theorem2_note = f"|p_bar| = {ac.offset_norm_m:.3g} m > c2 = {ac.c2_m:.3g} m"
            except ValueError as exc:
                ac.theorem2_note = f"Theorem 2 does not apply: {exc}"
        if lim:
            _limit_problems(ac, ts, v, wn, lim, "the slot")
        out.append(ac)
    return CheckReport(scn.name, out, rti)


def _limit_problems(ac: AgentCheck, ts, v, wn, lim, what):
    if v.max() > lim.v_max_mps + 1e-9:
        i = int(np.argmax(v))
        ac.problems.append(f"{what} needs {v[i]:.4g} m/s at t = {ts[i]:g} s, above v_max = {lim.v_max_mps:g} m/s")
    if v.min() < lim.v_min_mps - 1e-9:
        i = int(np.argmin(v))
        ac.problems.append(f"{what} needs {v[i]:.4g} m/s at t = {ts[i]:g} s, below v_min = {lim.v_min_mps:g} m/s")
    if wn.max() > lim.alpha_radps + 1e-9:
        i = int(np.argmax(wn))
        ac.problems.append(f"{what} needs |omega| = {wn[i]:.4g} rad/s at t = {ts[i]:g} s, above alpha = {lim.alpha_radps:g} rad/s")


def _reference_poses(scn, ts) -> np.ndarray:
    """The reference's configuration at the sample times, integrated at the scenario's dt."""
    from fwformation.geometry.lie import se3_exp

    dt = scn.dt_s
    ks = np.round(ts / dt).astype(int)
    xi = scn.reference.twist(np.arange(ks[-1] + 1) * dt)
    out = np.zeros((len(ts), 4, 4))
    g = scn.reference.g0.copy()
    j = 0
    steps = se3_exp(dt * xi)
    for k in range(ks[-1] + 1):
        while j < len(ks) and ks[j] == k:
            out[j] = g
            j += 1
        g = g @ steps[k]
    return out


def _beyond_text(value: float, bound: float) -> str:
    """``value`` (beyond ``bound``) to one decimal, or to as many as it takes not to read as the bound itself
    (17.97 below 18 is "17.97", not "18.0")."""
    for digits in (1, 2, 3, 4):
        text = f"{value:.{digits}f}"
        if float(text) != round(bound, digits):
            return text
    return f"{value:.10g}"


def envelope_check(scn, report: CheckReport, limits_of) -> CheckReport:
    """Add a 6-DOF airframe's envelope to a check: speed, load factor, bank, climb and descent rates.

    ``limits_of(k)`` gives agent ``k``'s airframe limits (the ``limits`` section
    of its YAML). Along the ideal formation of the whole run, each flown
    agent's path must keep its airspeed (the slot's velocity less the
    scenario's steady wind) within the airspeed envelope, turn with a load
    factor ``|a_n - g_perp| / g`` and a bank (the angle of that specific force
    from the vertical plane through the velocity) within the limits, climb no
    faster than the airframe's full-power climb rate at that airspeed
    (:func:`fwformation.formation.envelope.climb_rate_limit`) and descend no
    faster than it can at idle without gaining speed, at that airspeed (the
    kinematic model holds the speed in a dive, a glider cannot). Problems name the worst point of
    each violation (its value, time and reference segment).

    Each agent's least climb and descent margins over the run (``climb_margin_mps``,
    ``descent_margin_mps``: the full-power climb at the slot's airspeed less the slot's climb, the
    idle descent less its descent) are kept: in turbulence they are what the vertical gusts take
    (docs/flight_control.md, round 6: the climb margin predicts the random formations' errors).

    Margins that hold but are thin become ``warnings`` with the numbers: an
    airspeed within 5 % of an envelope edge, a bank beyond 80 % of the bank
    limit, a climb beyond 80 % of the full-power climb
    (:data:`~fwformation.formation.envelope.SPEED_MARGIN` and friends). Each
    agent's ``envelope_limits`` are the saturation limits the 6-DOF run's
    controller uses (:func:`fwformation.formation.envelope.envelope_controller_limits`).
    """
    from fwformation.constants import GRAVITY_MPS2
    from fwformation.formation.envelope import (BANK_MARGIN, CLIMB_MARGIN, SPEED_MARGIN, climb_rate_limit,
                                                envelope_controller_limits)

    ts = sample_times(scn, 2001)
    h, xi, _, _ = _formation_at(scn, ts)
    g_ref = _reference_poses(scn, ts)
    segs = scn.reference.segments
    wind = np.asarray(getattr(scn.environment, "wind_ned_mps", (0.0, 0.0, 0.0)), dtype=float)
    ctrl_lims = envelope_controller_limits(scn, limits_of, [a.v_required_mps for a in report.agents])

    def segment_of(t):
        for i, s in enumerate(segs):
            if s.until_s is None or t <= s.until_s:
                return i
        return len(segs) - 1

    grav = np.array([0.0, 0.0, GRAVITY_MPS2])
    for k, ac in enumerate(report.agents):
        lim = limits_of(k)
        if lim is None:
            continue
        cl = ctrl_lims[k]
        ac.envelope_limits = (cl.alpha_radps, cl.v_min_mps, cl.v_max_mps) if cl is not None else None
        R = g_ref[:, :3, :3] @ h[:, k, :3, :3]
        x, y, z = R[..., 0], R[..., 1], R[..., 2]
        V = xi[:, k, 3]
        Va = np.linalg.norm(V[:, None] * x - wind, axis=-1)
        a_n = V[:, None] * (xi[:, k, 2:3] * y - xi[:, k, 1:2] * z)
        f_n = a_n - (grav - np.sum(grav * x, axis=-1, keepdims=True) * x)
        n = np.linalg.norm(f_n, axis=-1) / GRAVITY_MPS2
        up = np.array([0.0, 0.0, -1.0])
        l0 = up - np.sum(up * x, axis=-1, keepdims=True) * x
        l0 /= np.maximum(np.linalg.norm(l0, axis=-1, keepdims=True), 1e-9)
        y0 = np.cross(x, l0)  # right, horizontal (FRD: a right bank is positive)
        bank = np.arctan2(np.sum(f_n * y0, axis=-1), np.sum(f_n * l0, axis=-1))
        climb = -V * x[:, 2]
        airspeed = "airspeed" if np.any(wind) else "speed"
        checks, thin = [], []
        lo, hi = (float(b) for b in lim.get("airspeed_envelope_mps", (0.0, np.inf)))
        checks.append(('lo', Va < lo, lo - Va, lambda i: f"{airspeed} {_beyond_text(Va[i], lo)} m/s below the airframe's {lo:g} m/s"))
        checks.append(('hi', Va > hi, Va - hi, lambda i: f"{airspeed} {_beyond_text(Va[i], hi)} m/s above the airframe's {hi:g} m/s"))
        near_lo = (Va >= lo) & (Va < lo * (1.0 + SPEED_MARGIN))
        near_hi = (Va <= hi) & (Va > hi * (1.0 - SPEED_MARGIN))
        thin.append(('lo', near_lo, Va, np.argmin, lambda i: f"{airspeed} {Va[i]:.2f} m/s is within {100 * SPEED_MARGIN:g} % of the "
                     f"envelope's minimum {lo:g} m/s ({100 * (Va[i] / lo - 1):.1f} % above it)"))
        thin.append(('hi', near_hi, Va, np.argmax, lambda i: f"{airspeed} {Va[i]:.2f} m/s is within {100 * SPEED_MARGIN:g} % of the "
                     f"envelope's maximum {hi:g} m/s ({100 * (1 - Va[i] / hi):.1f} % below it)"))
        if "max_load_factor" in lim:
            nmax = float(lim["max_load_factor"])
            checks.append(('n', n > nmax, n - nmax, lambda i: f"load factor {n[i]:.2f} above {nmax:g}"))
        if "max_bank_rad" in lim:
            bmax = float(lim["max_bank_rad"])
            ab = np.abs(bank)
            checks.append(('bank', ab > bmax, ab - bmax, lambda i: f"bank {np.degrees(bank[i]):.0f} deg beyond {np.degrees(bmax):.0f} deg"))
            thin.append(('bank', (ab <= bmax) & (ab > BANK_MARGIN * bmax), ab, np.argmax,
                         lambda i: f"bank {np.degrees(ab[i]):.1f} deg is beyond {100 * BANK_MARGIN:g} % of the "
                         f"{np.degrees(bmax):.0f} deg limit ({100 * ab[i] / bmax:.0f} %)"))
        if "max_climb_rate_mps" in lim or lim.get("climb_rate_table"):
            cmax = climb_rate_limit(lim, Va)
            ac.climb_margin_mps = float(np.min(cmax - climb))
            checks.append(('climb', climb > cmax, climb - cmax, lambda i: f"climb rate {climb[i]:.1f} m/s above the {cmax[i]:.3g} m/s full power gives"))
            frac = climb / np.maximum(cmax, 1e-9)
            thin.append(('climb', (climb <= cmax) & (frac > CLIMB_MARGIN), frac, np.argmax,
                         lambda i: f"climb rate {climb[i]:.2f} m/s is beyond {100 * CLIMB_MARGIN:g} % of the "
                         f"{cmax[i]:.3g} m/s full power gives at {Va[i]:.1f} m/s ({100 * frac[i]:.0f} %)"))
        if "max_descent_rate_mps" in lim or lim.get("descent_rate_table"):
            dmax = climb_rate_limit(lim, Va, "descent")
            ac.descent_margin_mps = float(np.min(dmax + climb))
            checks.append(('descent', -climb > dmax, -climb - dmax, lambda i: f"descent rate {-climb[i]:.1f} m/s above the {dmax[i]:.3g} m/s it can hold its speed in (idle glide)"))
        broken = set()
        for key, bad, excess, say in checks:
            if np.any(bad):
                broken.add(key)
                # the worst point (not the first crossing, where the value is the bound itself)
                idx = np.flatnonzero(bad)
                i = int(idx[np.argmax(excess[idx])])
                ac.problems.append(f"6-DOF: {say(i)} at t = {ts[i]:g} s (reference segment {segment_of(ts[i])})")
        for key, near, value, worst, say in thin:
            if key not in broken and np.any(near):
                idx = np.flatnonzero(near)
                i = int(idx[worst(value[idx])])
                ac.warnings.append(f"6-DOF margin: {say(i)} at t = {ts[i]:g} s (reference segment {segment_of(ts[i])})")
    return report
