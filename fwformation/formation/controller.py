"""The formation controller over the whole DAG: virtual parents, P-RTI slots, Theorem 3, saturation.

:class:`FormationController` is the batched numpy definition, level by level down the DAG;
:class:`fwformation.formation.kernels.FastFormationController` is the same step compiled with Numba
(equal to 1e-10, ``tests/equivalence/test_fastctrl.py``). :func:`make_controller` picks one.
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass

import numpy as np

from fwformation.errors import SimulationFault
from fwformation.formation.control import rti_control, saturate
from fwformation.formation.feasibility import feasible_attitude
from fwformation.formation.topology import agent_group_arrays, convex_combination_twist
from fwformation.geometry.lie import se3_exp, se3_from_rp, se3_inv, so3_log

__all__ = ["ControlOutput", "FormationController", "make_controller"]

log = logging.getLogger(__name__)


@dataclass
class ControlOutput:
    """One controller step for N agents.

    Attributes
    ----------
    cmd : array, shape (N, 6)
        Saturated commands, body twists ordered (omega rad/s, v m/s), FRD.
    raw : array, shape (N, 6)
        The commands before saturation.
    active : array of bool, shape (N,)
        Whether the saturation was active.
    pos_err_m : array, shape (N,)
        Position error to the agent's slot, m.
    att_err_rad : array, shape (N,)
        Attitude error to the slot, rad.
    R_bar : array, shape (N, 3, 3)
        The slots' rotations (Theorem 1), body -> NED.
    src : array, shape (N, 6), optional
        The twist each agent reports to its children; None: its command.
    """
    cmd: np.ndarray  # (N, 6) saturated commands (omega, v)
    raw: np.ndarray  # (N, 6) before saturation
    active: np.ndarray  # (N,) saturation active
    pos_err_m: np.ndarray  # (N,)
    att_err_rad: np.ndarray  # (N,)
    R_bar: np.ndarray  # (N, 3, 3)
    src: np.ndarray | None = None  # (N, 6) the twist each agent reports to its children; None: its command


class FormationController:
    """Theorem 3 for the whole DAG, batched per (level, number of parents).

    ``compiled`` is false: this is the numpy definition, which no compiled lane can run.

    Parameters
    ----------
    scenario : Scenario
    """

    compiled = False

    def __init__(self, scenario):
        self.scn = scenario
        dag = scenario.dag
        c = scenario.controller
        n = dag.n
        self.n = n
        self.root = dag.root
        self.kp, self.ka = c.kp, c.ka
        self.method = c.virtual_parent_twist
        self.form = c.attitude_form
        self.prti = c.prti_feedforward  # none | finite_difference | ideal | exact
        inf = np.inf
        lims = [scenario.limits_of(k) for k in range(n)]
        self.alpha = np.array([l.alpha_radps if l else inf for l in lims])
        self.vmin = np.array([l.v_min_mps if l else -inf for l in lims])
        self.vmax = np.array([l.v_max_mps if l else inf for l in lims])
        self.groups = [agent_group_arrays(scenario, ks, par) for ks, par in dag.groups()]
        self.dt = scenario.dt_s
        self.reset()

    def reset(self):
        """Forget the previous step (the finite-difference P-RTI feed-forward starts afresh)."""
        self._R_prev = None

    def step(self, g_ref, xi_ref, g, xi_measured=None, slot_rates=None, views=None) -> ControlOutput:
        """Commands for every agent at one instant.

        Parameters
        ----------
        g_ref : array, shape (4, 4)
            The reference's configuration.
        xi_ref : array, shape (6,)
            The reference's twist now.
        g : array, shape (N, 4, 4)
            The agents' controlled frames.
        xi_measured : array, shape (N, 6), optional
            Measured twists to use as the parents' twists; by default each
            parent's command of this step.
        slot_rates : array, optional
            The feed-forward table's row of this step (zero if None). With
            ``prti_feedforward: ideal``, shape (N, 3): each slot's angular rate
            ``(R_bar^T dR_bar/dt)^vee`` in the rigid ideal formation. With
            ``exact``, shape (N, 12) (:func:`fwformation.formation.prti.exact_feedforward`):
            ``[:, :6]`` the slot twist Theorem 3 adds (the chord of the ideal
            trajectory over the step less the virtual leader's velocity), ``[:, 6:]``
            what each agent takes off its command in the twist its children
            see (unless ``xi_measured`` gives them measured ones).
        views : tuple ``(eoff (N,), pv (E, 19), hold (N, 8))``, optional
            Links (:mod:`fwformation.sim.knowledge`): each edge's own view of its
            parent instead of the parent's present state (``pv``: R row-major,
            p, omega, v, and a flag for "the present state"), and the
            followers that fly a given fallback command (``hold``: flag,
            command, saturated), as :func:`fwformation.formation.kernels._step` takes them.
        """
        n = self.n
        cmd = np.zeros((n, 6))
        raw = np.zeros((n, 6))
        active = np.zeros(n, dtype=bool)
        pos_err = np.zeros(n)
        att_err = np.zeros(n)
        R_bar = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
        r = self.root
        raw[r] = rti_control(g_ref, xi_ref, g[r], np.eye(4), self.kp, self.ka)
        c, a = saturate(raw[r], (self.alpha[r], self.vmin[r], self.vmax[r]))
        cmd[r], active[r] = c, a
        e = se3_inv(g_ref) @ g[r]
        pos_err[r] = np.linalg.norm(e[:3, 3])
        att_err[r] = np.linalg.norm(so3_log(e[:3, :3]))
        exact = self.prti == "exact" and slot_rates is not None
        if xi_measured is not None:
            src = xi_measured
        elif exact:  # the parents' twists at t_k: their commands less the step's correction
            src = np.zeros((n, 6))
            src[r] = cmd[r] - slot_rates[r, 6:]
        else:
            src = cmd
        for idx, par, lam, pbar, phi, ident in self.groups:
            gs = g[par]
            xs = src[par]
            if views is not None:
                gs, xs = _edge_views(views, idx, gs, xs)
            if par.shape[1] == 1:
                gG, xG = gs[:, 0], xs[:, 0]
            else:
                gG, xG = convex_combination_twist(gs, xs, lam, self.method)
            try:
                Rb, _ = feasible_attitude(xG[:, :3], xG[:, 3:], pbar, phi, self.form)
            except ValueError as exc:
                raise SimulationFault(str(exc), self.scn.agents[int(idx[0])].id) from None
            if ident.any():
                Rb[ident] = np.eye(3)
            R_bar[idx] = Rb
            gbar = se3_from_rp(Rb, pbar)
            xi_bar = None
            if self.prti == "finite_difference" and self._R_prev is not None:
                xi_bar = np.zeros((len(idx), 6))
                xi_bar[:, :3] = so3_log(np.swapaxes(self._R_prev[idx], -1, -2) @ Rb) / self.dt
            elif self.prti in ("ideal", "exact"):
                xi_bar = np.zeros((len(idx), 6))
                if exact:
                    xi_bar[:] = slot_rates[idx, :6]
                elif slot_rates is not None:
                    xi_bar[:, :3] = slot_rates[idx]
            u = rti_control(gG, xG, g[idx], gbar, self.kp, self.ka, xi_bar)
            raw[idx] = u
            c, a = saturate(u, (self.alpha[idx], self.vmin[idx], self.vmax[idx]))
            cmd[idx], active[idx] = c, a
            if exact and xi_measured is None:
                src[idx] = c - slot_rates[idx, 6:]
            e = se3_inv(gG @ gbar) @ g[idx]
            pos_err[idx] = np.linalg.norm(e[:, :3, 3], axis=-1)
            att_err[idx] = np.linalg.norm(so3_log(e[:, :3, :3]), axis=-1)
            if views is not None and len(views[2]):  # the followers on their fallback: the given command
                held = idx[views[2][idx, 0] != 0.0]
                cmd[held] = raw[held] = views[2][held, 1:7]
                active[held] = views[2][held, 7] != 0.0
                pos_err[held] = att_err[held] = np.nan
                R_bar[held] = np.eye(3) if self._R_prev is None else self._R_prev[held]
                if exact and xi_measured is None:  # off its slot: no step correction to take off
                    src[held] = cmd[held]
        self._R_prev = R_bar
        return ControlOutput(cmd, raw, active, pos_err, att_err, R_bar,
                             src if exact and xi_measured is None else None)


def _edge_views(views, idx, gs, xs):
    """The parents' configurations (n, M, 4, 4) and twists (n, M, 6) of the agents ``idx`` as their
    links show them: each edge's view where it is not the parent's present state."""
    eoff, pv = views[0], views[1]
    e = eoff[idx][:, None] + np.arange(gs.shape[1])
    rows = pv[e]
    seen = rows[..., 18] == 0.0
    if not seen.any():
        return gs, xs
    gs, xs = gs.copy(), xs.copy()
    gv = np.zeros(rows.shape[:-1] + (4, 4))
    gv[..., :3, :3] = rows[..., :9].reshape(rows.shape[:-1] + (3, 3))
    gv[..., :3, 3] = rows[..., 9:12]
    gv[..., 3, 3] = 1.0
    gs[seen] = gv[seen]
    xs[seen] = rows[seen][:, 12:18]
    return gs, xs


def make_controller(scenario, engine: str = "auto"):
    """The formation controller: ``"numba"`` (compiled), ``"numpy"`` (the reference) or ``"auto"``."""
    if engine not in ("auto", "numba", "numpy"):
        raise ValueError(f"engine must be auto, numba or numpy, got {engine!r}")
    if engine != "numpy":
        try:
            from numba.core.errors import NumbaPerformanceWarning

            from fwformation.formation.kernels import FastFormationController
        except ImportError:  # pragma: no cover - numba is a declared dependency
            if engine == "numba":
                raise
            log.info("numba is not available: using the numpy controller")
        else:
            # compile-time advice about array layouts, not a problem of the run
            warnings.filterwarnings("ignore", category=NumbaPerformanceWarning)
            return FastFormationController(scenario)
    return FormationController(scenario)
