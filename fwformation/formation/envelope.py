"""An airframe's flight envelope as the formation controller's saturation limits, and its margins.

Pure functions of an airframe's ``limits`` mapping (the ``limits:`` section of
its YAML, SI units, angles in rad) and of the scenario: nothing here knows
JSBSim. The JSBSim backend hands the controller a scenario narrowed by
:func:`with_envelope_limits`, and ``fwformation check --backend jsbsim`` reports
the margins of :func:`envelope_margins` (through
:func:`fwformation.formation.ideal.envelope_check`).

The limits a slot's command is saturated to (Theorem 2's ``|omega| <= alpha``,
``v_min <= v <= v_max``):

* **speed**: the airframe's envelope ``airspeed_envelope_mps`` intersected
  with the scenario's range (the scenario may narrow it, never widen it);
* **turn rate**: ``alpha = a_max / V``, where ``a_max`` is the horizontal
  acceleration of a level turn at the bank limit,
  ``g min(tan(max_bank), sqrt(n_max^2 - 1))`` (:func:`turn_acceleration_limit`),
  and ``V`` the highest speed the slot needs over the run (so that the
  commanded turn at the slot's own speed never asks for more than the bank
  limit), again only narrowing the scenario's ``alpha``;
* **climb and descent** are a limit on the flight-path angle, not on the twist:
  the ``energy`` inner loop enforces them (:func:`climb_rate_limit`).

Margins (:func:`envelope_margins`): a warning when a slot needs an airspeed
within 5 % of an envelope edge, a bank beyond 80 % of the limit, or a climb
beyond 80 % of what the thrust gives at that speed; in turbulence, also when
its least climb or descent margin is less than :data:`GUST_POWER_MARGIN` times
the vertical gusts' RMS (``fwformation.backends.jsbsim.airframe.envelope_report``,
which knows the weather).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from fwformation.constants import GRAVITY_MPS2
from fwformation.formation.control import Limits

__all__ = ["SPEED_MARGIN", "BANK_MARGIN", "CLIMB_MARGIN", "GUST_POWER_MARGIN", "turn_acceleration_limit", "climb_rate_limit",
           "envelope_controller_limits", "with_envelope_limits"]

#: a warning when the needed airspeed is within this fraction of an envelope edge
SPEED_MARGIN = 0.05
#: a warning when the needed bank is beyond this fraction of the bank limit
BANK_MARGIN = 0.80
#: a warning when the needed climb rate is beyond this fraction of the full-power climb
CLIMB_MARGIN = 0.80
#: in turbulence, a warning when a slot's least climb margin (full-power climb less its climb) or descent margin
#: (idle descent less its descent) is below this many RMS of the vertical gusts (docs/flight_control.md, rounds 7
#: and 8: chosen on the climb side on seeds 0-8, tested on seeds 9-24; both sides tested on seeds 25-88)
GUST_POWER_MARGIN = 1.5


def turn_acceleration_limit(limits: dict) -> float:
    """The horizontal acceleration of a level turn at the airframe's bank and load-factor limits, m/s^2.

    ``g tan(max_bank_rad)``, and no more than ``g sqrt(max_load_factor^2 - 1)``;
    ``inf`` when the airframe gives neither.
    """
    a = math.inf
    if "max_bank_rad" in limits:
        a = min(a, GRAVITY_MPS2 * math.tan(float(limits["max_bank_rad"])))
    if "max_load_factor" in limits:
        n = float(limits["max_load_factor"])
        a = min(a, GRAVITY_MPS2 * math.sqrt(max(n * n - 1.0, 0.0)))
    return a


def climb_rate_limit(limits: dict, airspeed_mps, kind: str = "climb") -> np.ndarray:
    """The full-power climb rate (or, ``kind="descent"``, the idle descent that holds the speed) at
    the given airspeeds (m/s, shape of ``airspeed_mps``).

    From ``climb_rate_table`` / ``descent_rate_table`` (pairs ``[airspeed m/s, rate m/s]``, as
    ``fwformation tune`` measures them; interpolated, held at its ends) when the airframe has one,
    else the constant ``max_climb_rate_mps`` / ``max_descent_rate_mps`` (``inf`` without either).
    """
    v = np.asarray(airspeed_mps, dtype=float)
    table = limits.get(f"{kind}_rate_table")
    if table:
        t = np.asarray(table, dtype=float)
        return np.interp(v, t[:, 0], t[:, 1])
    return np.full(v.shape, float(limits.get(f"max_{kind}_rate_mps", math.inf)))


def envelope_controller_limits(scn, limits_of, v_required=None) -> list:
    """Each agent's saturation limits on a 6-DOF airframe: the scenario's, narrowed by the envelope.

    Parameters
    ----------
    scn : Scenario
    limits_of : callable
        ``limits_of(k)`` -> agent ``k``'s airframe ``limits`` mapping, or None
        (not flown: a virtual root keeps the scenario's limits).
    v_required : sequence of (float, float), optional
        Each agent's lowest and highest required speed over the run (m/s), as
        :func:`fwformation.formation.ideal.check_scenario` reports them;
        computed when not given.

    Returns
    -------
    list of Limits or None, one per agent
        ``None`` only where neither the scenario nor the airframe bounds the agent.
        Where the scenario's speed range does not overlap the envelope the
        scenario's is kept (``check --backend jsbsim`` calls it infeasible).
    """
    if v_required is None:
        from fwformation.formation.ideal import check_scenario

        v_required = [a.v_required_mps for a in check_scenario(scn).agents]
    out = []
    for k in range(scn.dag.n):
        own = scn.limits_of(k)
        lim = limits_of(k)
        if lim is None:
            out.append(own)
            continue
        lo, hi = (float(x) for x in lim.get("airspeed_envelope_mps", (0.0, math.inf)))
        s_alpha, s_lo, s_hi = (own.alpha_radps, own.v_min_mps, own.v_max_mps) if own else (math.inf, 0.0, math.inf)
        v_lo, v_hi = max(lo, s_lo), min(hi, s_hi)
        if not v_lo < v_hi:  # no overlap: infeasible, reported by the check; keep the scenario's
            v_lo, v_hi = (s_lo, s_hi) if own else (lo, hi)
        v_ref = min(max(float(v_required[k][1]), v_lo), v_hi)
        a_max = turn_acceleration_limit(lim)
        alpha = min(s_alpha, a_max / max(v_ref, 1e-6))
        if not math.isfinite(alpha) and not math.isfinite(v_hi) and v_lo <= 0.0:
            out.append(own)
            continue
        out.append(Limits(alpha, v_lo, v_hi))
    return out


def with_envelope_limits(scn, limits_of):
    """A copy of the scenario whose every flown agent carries its :func:`envelope_controller_limits`.

    The formation controller built from it saturates each command to what the
    agent's airframe can follow. Agents whose limits do not change keep their spec.
    """
    lims = envelope_controller_limits(scn, limits_of)
    agents = list(scn.agents)
    for k, lim in enumerate(lims):
        if lim is not None and lim != scn.limits_of(k):
            agents[k] = replace(agents[k], limits=lim)
    return replace(scn, agents=tuple(agents))
