"""The RTI formation controller (paper Theorem 3) and input saturation.

Pure, batched functions of arrays; they know nothing of backends or time.

Theorem 3. With ``g_LF = g_L^-1 g_F`` and the slot ``g_bar``:

    Xi = (Omega, Lambda) = -k_p log(g_bar^-1 g_LF)^vee + Ad_{g_LF^-1} xi_L   (eq. 43)
    Lambda_NH = (Lambda_x, 0, 0)                                             (eq. 44)
    Omega_AD  = log(R_y)^vee + log(R_z)^vee                                  (eq. 49)
    omega_F = Omega + k_a Omega_AD,  v_F = Lambda_NH                          (eq. 50)

``R_z`` is the rotation about body z taking ``e1`` to ``n/|n|``,
``n = (Lambda_x, Lambda_y, 0)``; ``R_y`` the rotation about body y taking ``e1``
to ``m/|m|``, ``m = (Lambda_x, 0, Lambda_z)``. Their logarithms are
``(0, 0, atan2(Lambda_y, Lambda_x))`` and ``(0, atan2(-Lambda_z, Lambda_x), 0)``.

Correction: eq. (48) prints ``R_y = [m/|m|, e2, m_perp/|m_perp|]`` with
``m_perp = e2 x m``. Its determinant is -1 (``e2 x m_perp = -m``), so it is a
reflection and ``log_SO(3)`` is undefined for it. The proper rotation has the
third column ``-m_perp/|m_perp| = (m/|m|) x e2``; :func:`rotation_y` builds it and
:func:`paper_rotation_y` the printed matrix, for the test that shows the defect.

P-RTI. When the slot's attitude ``R_bar(t)`` changes (a time-varying parent
twist), the virtual leader ``g_C = g_L g_bar(t)`` moves with
``xi_C = Ad_{g_bar^-1} xi_L + xi_bar``, ``xi_bar = (g_bar^-1 d g_bar/dt)^vee``;
the paper's virtual-leader velocity ``xi_C = Ad_{g_bar^-1} xi_L`` leaves ``xi_bar`` out. Pass ``xi_bar`` to
:func:`rti_control` to feed it forward (it enters as ``Ad_{g_CF^-1} xi_bar``).

One source: :func:`standard_velocity`, :func:`additional_angular_velocity`, :func:`rti_control`
and :func:`saturate` are batched wrappers over the scalar kernels of
:mod:`fwformation.formation.laws` (the compiled controller step calls the same kernels);
:func:`rotation_z`, :func:`rotation_y` and :func:`paper_rotation_y` build the paper's rotations
of eqs. (46)-(48) as matrices, the independent definitions the tests check the kernels against.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from fwformation import _kernel_cache  # noqa: F401  - before any @njit: one cache stamp for every kernel file
from fwformation.formation import laws
from fwformation.geometry.lie import check_matrices, check_vectors

__all__ = [
    "Limits",
    "standard_velocity",
    "additional_angular_velocity",
    "rotation_z",
    "rotation_y",
    "paper_rotation_y",
    "rti_control",
    "saturate",
]


def _flat(a, shape, tail):
    """``a`` broadcast to ``shape + tail``, as a C-contiguous float64 (m, *tail) array."""
    b = np.broadcast_to(np.asarray(a, dtype=np.float64), shape + tail)
    return np.ascontiguousarray(b).reshape((-1,) + tail)


@njit(cache=True, error_model="numpy", inline="always")
def _r9(R, i):
    return (R[i, 0, 0], R[i, 0, 1], R[i, 0, 2], R[i, 1, 0], R[i, 1, 1], R[i, 1, 2], R[i, 2, 0], R[i, 2, 1], R[i, 2, 2])


@njit(cache=True, error_model="numpy", inline="always")
def _p3(g, i):
    return (g[i, 0, 3], g[i, 1, 3], g[i, 2, 3])


@njit(cache=True, error_model="numpy", inline="always")
def _v3(x, i, o):
    return (x[i, o], x[i, o + 1], x[i, o + 2])


@njit(cache=True, error_model="numpy")
def _rti_all(gL, xiL, gF, gb, kp, ka, xib, use_xibar, nonholonomic, out):
    """Eq. (43) (``nonholonomic`` false) or Theorem 3 unsaturated (true) for every row."""
    for i in range(out.shape[0]):
        Ow, Lv, _p, _x = laws.standard_velocity(_r9(gL, i), _p3(gL, i), _v3(xiL, i, 0), _v3(xiL, i, 3),
                                                _r9(gF, i), _p3(gF, i), _r9(gb, i), _p3(gb, i), kp[i],
                                                _v3(xib, i, 0), _v3(xib, i, 3), use_xibar)
        if nonholonomic:
            w, vx = laws.nonholonomic(Ow, Lv, ka[i])
            out[i, 0], out[i, 1], out[i, 2] = w
            out[i, 3], out[i, 4], out[i, 5] = vx, 0.0, 0.0
        else:
            out[i, 0], out[i, 1], out[i, 2] = Ow
            out[i, 3], out[i, 4], out[i, 5] = Lv


def _rti(g_L, xi_L, g_F, g_bar, k_p, k_a, xi_bar, nonholonomic):
    g_L = check_matrices(g_L, 4, "g_L")
    g_F = check_matrices(g_F, 4, "g_F")
    g_bar = check_matrices(g_bar, 4, "g_bar")
    xi_L = check_vectors(xi_L, 6, "xi_L")
    parts = [g_L.shape[:-2], g_F.shape[:-2], g_bar.shape[:-2], xi_L.shape[:-1], np.shape(k_p), np.shape(k_a)]
    if xi_bar is not None:
        xi_bar = check_vectors(xi_bar, 6, "xi_bar")
        parts.append(xi_bar.shape[:-1])
    shape = np.broadcast_shapes(*parts)
    out = np.empty((int(np.prod(shape, dtype=np.int64)), 6))
    xib = _flat(xi_bar, shape, (6,)) if xi_bar is not None else np.zeros((1, 6))
    _rti_all(_flat(g_L, shape, (4, 4)), _flat(xi_L, shape, (6,)), _flat(g_F, shape, (4, 4)),
             _flat(g_bar, shape, (4, 4)), _flat(k_p, shape, ()), _flat(k_a, shape, ()),
             xib, xi_bar is not None, nonholonomic, out)
    return out.reshape(shape + (6,))


def standard_velocity(g_L, xi_L, g_F, g_bar, k_p, xi_bar=None) -> np.ndarray:
    """The fully actuated law ``Xi`` of eq. (43), shape (..., 6).

    Parameters
    ----------
    g_L, g_F, g_bar : array, shape (..., 4, 4)
        Leader (virtual parent), follower and slot.
    xi_L : array, shape (..., 6)
        The leader's body twist.
    k_p : float or array, shape (...)
    xi_bar : array, shape (..., 6), optional
        The slot's own body twist ``(g_bar^-1 d g_bar/dt)^vee`` (P-RTI feed-forward).
    """
    return _rti(g_L, xi_L, g_F, g_bar, k_p, 0.0, xi_bar, False)


@njit(cache=True, error_model="numpy")
def _omega_ad_all(lam, out):
    for i in range(lam.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = laws.omega_ad(lam[i, 0], lam[i, 1], lam[i, 2])


def additional_angular_velocity(Lambda) -> np.ndarray:
    """``Omega_AD = log(R_y)^vee + log(R_z)^vee`` (eq. 49) for ``Lambda`` (..., 3) -> (..., 3), rad/s.

    A zero ``n`` or ``m`` (``Lambda`` along a body axis the rotation leaves
    alone) gives the identity rotation and no correction.
    """
    lam = check_vectors(Lambda, 3, "Lambda")
    out = np.empty(lam.shape[:-1] + (3,))
    _omega_ad_all(_flat(lam, lam.shape[:-1], (3,)), out.reshape(-1, 3))
    return out


def rotation_z(Lambda) -> np.ndarray:
    """``R_z = [n/|n|, n_perp/|n_perp|, e3]`` of eq. (46), ``n_perp = e3 x n``; (..., 3) -> (..., 3, 3)."""
    lam = check_vectors(Lambda, 3, "Lambda")
    a = np.arctan2(lam[..., 1], lam[..., 0])
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(lam.shape[:-1] + (3, 3))
    R[..., 0, 0], R[..., 0, 1] = c, -s
    R[..., 1, 0], R[..., 1, 1] = s, c
    R[..., 2, 2] = 1.0
    return R


def rotation_y(Lambda) -> np.ndarray:
    """The proper rotation about y taking ``e1`` to ``m/|m|``: ``[m/|m|, e2, (m/|m|) x e2]``."""
    lam = check_vectors(Lambda, 3, "Lambda")
    a = np.arctan2(-lam[..., 2], lam[..., 0])
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(lam.shape[:-1] + (3, 3))
    R[..., 0, 0], R[..., 0, 2] = c, s
    R[..., 1, 1] = 1.0
    R[..., 2, 0], R[..., 2, 2] = -s, c
    return R


def paper_rotation_y(Lambda) -> np.ndarray:
    """``R_y`` exactly as printed in eq. (48): ``[m/|m|, e2, m_perp/|m_perp|]``, ``m_perp = e2 x m``.

    Its determinant is -1: kept only to document and test the correction.
    """
    lam = check_vectors(Lambda, 3, "Lambda")
    m = np.stack([lam[..., 0], np.zeros_like(lam[..., 0]), lam[..., 2]], axis=-1)
    m_perp = np.cross(np.array([0.0, 1.0, 0.0]), m)
    e2 = np.broadcast_to(np.array([0.0, 1.0, 0.0]), m.shape)
    m_hat = m / np.linalg.norm(m, axis=-1, keepdims=True)
    mp_hat = m_perp / np.linalg.norm(m_perp, axis=-1, keepdims=True)
    return np.stack([m_hat, e2, mp_hat], axis=-1)


def rti_control(g_L, xi_L, g_F, g_bar, k_p, k_a, xi_bar=None) -> np.ndarray:
    """Theorem 3: the follower's nonholonomic twist command.

    Parameters
    ----------
    g_L : array, shape (..., 4, 4)
        The (virtual) parent's configuration.
    xi_L : array, shape (..., 6)
        The (virtual) parent's body twist ``(omega, v)``.
    g_F : array, shape (..., 4, 4)
        The follower's configuration.
    g_bar : array, shape (..., 4, 4)
        The slot ``(R_bar, p_bar)`` in the parent's body frame.
    k_p, k_a : float or array, shape (...)
        The logarithmic-feedback and the coupling gains (positive).
    xi_bar : array, shape (..., 6), optional
        The slot's own twist for a P-RTI slot; ``None`` is the paper's law.

    Returns
    -------
    array, shape (..., 6)
        ``(omega_F, v_F)`` with ``v_F = (Lambda_x, 0, 0)``; not saturated
        (see :func:`saturate`).
    """
    return _rti(g_L, xi_L, g_F, g_bar, k_p, k_a, xi_bar, True)


@dataclass(frozen=True)
class Limits:
    """Input bounds of Theorem 2: ``|omega| <= alpha_radps``, ``v_min_mps <= v_x <= v_max_mps``."""

    alpha_radps: float
    v_min_mps: float
    v_max_mps: float


def saturate(xi, limits):
    """Saturate twist commands: scale ``omega`` onto the ball ``|omega| <= alpha``, clip ``v_x``.

    Parameters
    ----------
    xi : array, shape (..., 6)
    limits : Limits, or a tuple ``(alpha, v_min, v_max)`` of floats or arrays of shape (...)

    Returns
    -------
    xi_sat : array, shape (..., 6)
        The direction of ``omega`` is kept; ``v_y = v_z = 0``.
    active : bool array, shape (...)
        Where any bound was active.
    """
    xi = check_vectors(xi, 6, "xi")
    if isinstance(limits, Limits):
        alpha, vmin, vmax = limits.alpha_radps, limits.v_min_mps, limits.v_max_mps
    else:
        alpha, vmin, vmax = limits
    shape = np.broadcast_shapes(xi.shape[:-1], np.shape(alpha), np.shape(vmin), np.shape(vmax))
    out = np.empty(shape + (6,))
    active = np.empty(shape, dtype=bool)
    _saturate_all(_flat(xi, shape, (6,)), _flat(alpha, shape, ()), _flat(vmin, shape, ()), _flat(vmax, shape, ()),
                  out.reshape(-1, 6), active.reshape(-1))
    return out, (active[()] if active.ndim == 0 else active)


@njit(cache=True, error_model="numpy")
def _saturate_all(xi, alpha, vmin, vmax, out, active):
    for i in range(xi.shape[0]):
        w0, w1, w2, v, act = laws.saturate(xi[i, 0], xi[i, 1], xi[i, 2], xi[i, 3], alpha[i], vmin[i], vmax[i])
        out[i, 0], out[i, 1], out[i, 2], out[i, 3], out[i, 4], out[i, 5] = w0, w1, w2, v, 0.0, 0.0
        active[i] = act
