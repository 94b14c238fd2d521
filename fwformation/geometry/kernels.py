"""Scalar SE(3) kernels, compiled with Numba: the one implementation of every Lie-group formula.

The batched public API (:mod:`fwformation.geometry.lie`) and the compiled controller
(:mod:`fwformation.formation.kernels`) both call these. A 3-vector is a 3-tuple, a rotation a
row-major 9-tuple, a configuration the pair ``(R, p)``: LLVM keeps them in registers, so nothing
here allocates. Products that would be 4x4 or 6x6 matrices are applied to vectors in closed form
(``hat(w) x = w x x``, ``(R, p)^-1 (S, q) = (R^T S, R^T (q - p))``); a matrix, where the batched API
returns one, is the map applied to the basis vectors.

Conventions (:mod:`fwformation.geometry.frames`): twists ``(omega, v)``, ``g = (R, p)`` with ``R``
body-to-world. Below ``SER`` rad the coefficient functions use their Taylor series, so nothing
divides by a number near zero; above ``NEAR_PI`` the logarithm takes its axis from the symmetric
part of ``R``. With ``NUMBA_DISABLE_JIT=1`` the same source runs as plain Python, for debugging.
The independent oracles (``scipy.linalg.expm``/``logm``, finite differences) are in the tests.
"""

from __future__ import annotations

import math

from numba import njit

from fwformation import _kernel_cache  # noqa: F401  - before any @njit: one cache stamp for every kernel file

SER = 0.2  # the series below this angle (rad), near pi the symmetric-part axis above NEAR_PI
NEAR_PI = 2.6


# The coefficient functions of the rotation angle (series below SER), one per
# use so that no call computes what it does not need; divisions by constants
# are multiplications by their reciprocals (the same series, rounded once more).
@njit(cache=True, error_model="numpy")
def coef_a(t):
    """A = sin t / t."""
    if t < SER:
        t2 = t * t
        return 1.0 - t2 * (1 / 6) * (1.0 - t2 * (1 / 20) * (1.0 - t2 * (1 / 42) * (1.0 - t2 * (1 / 72))))
    return math.sin(t) / t


@njit(cache=True, error_model="numpy")
def coef_bc(t):
    """B = (1 - cos t) / t^2, C = (t - sin t) / t^3."""
    if t < SER:
        t2 = t * t
        b = 0.5 - t2 * (1 / 24) * (1.0 - t2 * (1 / 30) * (1.0 - t2 * (1 / 56) * (1.0 - t2 * (1 / 90))))
        c = 1 / 6 - t2 * (1 / 120) * (1.0 - t2 * (1 / 42) * (1.0 - t2 * (1 / 72) * (1.0 - t2 * (1 / 110))))
        return b, c
    s, co = math.sin(t), math.cos(t)
    return (1.0 - co) / (t * t), (t - s) / (t * t * t)


@njit(cache=True, error_model="numpy")
def coef_abc(t):
    """The SO(3) exp coefficients ``(sin t / t, (1 - cos t) / t^2, (t - sin t) / t^3)`` of an angle t >= 0 (rad); Taylor series below ``SER``."""
    if t < SER:
        b, c = coef_bc(t)
        return coef_a(t), b, c
    s, co = math.sin(t), math.cos(t)
    return s / t, (1.0 - co) / (t * t), (t - s) / (t * t * t)


@njit(cache=True, error_model="numpy")
def coef_d(t):
    """D = 1/t^2 - sin t / (2 t (1 - cos t)), the w^2 coefficient of the inverse Jacobian."""
    if t < SER:
        t2 = t * t
        return 1 / 12 + t2 * (1 / 720 + t2 * (1 / 30240 + t2 * (1 / 1209600 + t2 * (1 / 47900160))))
    s, co = math.sin(t), math.cos(t)
    return 1.0 / (t * t) - s / (2.0 * t * (1.0 - co))


@njit(cache=True, error_model="numpy")
def coef_q(t):
    """The coefficients of the SE(3) exp's left-Jacobian term Q(omega, v) for an angle t >= 0 (rad); Taylor series below ``SER``."""
    if t < SER:
        t2 = t * t
        c1 = 1 / 6 + t2 * (-1 / 120 + t2 * (1 / 5040 + t2 * (-1 / 362880 + t2 * (1 / 39916800))))
        c2 = 1 / 24 + t2 * (-1 / 720 + t2 * (1 / 40320 + t2 * (-1 / 3628800 + t2 * (1 / 479001600))))
        c3 = 1 / 120 + t2 * (-1 / 2520 + t2 * (1 / 120960 + t2 * (-1 / 9979200 + t2 * (1 / 1245404160))))
        return c1, c2, c3
    s, co = math.sin(t), math.cos(t)
    t2 = t * t
    return (t - s) / (t2 * t), (t2 + 2.0 * co - 2.0) / (2.0 * t2 * t2), (2.0 * t - 3.0 * s + t * co) / (2.0 * t2 * t2 * t)


# ---------------------------------------------------------------------------
# Scalar SE(3) algebra. A 3-vector is a 3-tuple, a rotation a row-major
# 9-tuple, a configuration the pair (R, p): LLVM keeps them in registers, so
# nothing below allocates. Products that the numpy reference forms as 4x4 or
# 6x6 matrices are applied to vectors in closed form (hat(w) x = w x x,
# hat(w)^2 x = w x (w x x), (R, p)^-1 (S, q) = (R^T S, R^T (q - p))): the same
# mathematics, rounded in a different order (the tests compare to 1e-10).

I3 = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
Z3 = (0.0, 0.0, 0.0)


@njit(cache=True, error_model="numpy")
def cross(a, b):
    """The cross product ``a x b`` of two 3-vectors (tuples or arrays), as a tuple."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=True, error_model="numpy")
def dot(a, b):
    """The dot product of two 3-vectors."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True, error_model="numpy")
def norm(a):
    """The Euclidean norm of a 3-vector."""
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


@njit(cache=True, error_model="numpy")
def add(a, b):
    """``a + b`` of two 3-vectors, as a tuple."""
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@njit(cache=True, error_model="numpy")
def sub(a, b):
    """``a - b`` of two 3-vectors, as a tuple."""
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@njit(cache=True, error_model="numpy")
def scale(s, a):
    """``s a``: a 3-vector times a scalar, as a tuple."""
    return (s * a[0], s * a[1], s * a[2])


@njit(cache=True, error_model="numpy")
def mv(R, x):
    """R x."""
    return (R[0] * x[0] + R[1] * x[1] + R[2] * x[2],
            R[3] * x[0] + R[4] * x[1] + R[5] * x[2],
            R[6] * x[0] + R[7] * x[1] + R[8] * x[2])


@njit(cache=True, error_model="numpy")
def mtv(R, x):
    """R^T x."""
    return (R[0] * x[0] + R[3] * x[1] + R[6] * x[2],
            R[1] * x[0] + R[4] * x[1] + R[7] * x[2],
            R[2] * x[0] + R[5] * x[1] + R[8] * x[2])


@njit(cache=True, error_model="numpy")
def mm(A, B):
    """A B."""
    return (A[0] * B[0] + A[1] * B[3] + A[2] * B[6],
            A[0] * B[1] + A[1] * B[4] + A[2] * B[7],
            A[0] * B[2] + A[1] * B[5] + A[2] * B[8],
            A[3] * B[0] + A[4] * B[3] + A[5] * B[6],
            A[3] * B[1] + A[4] * B[4] + A[5] * B[7],
            A[3] * B[2] + A[4] * B[5] + A[5] * B[8],
            A[6] * B[0] + A[7] * B[3] + A[8] * B[6],
            A[6] * B[1] + A[7] * B[4] + A[8] * B[7],
            A[6] * B[2] + A[7] * B[5] + A[8] * B[8])


@njit(cache=True, error_model="numpy")
def mtm(A, B):
    """A^T B."""
    return (A[0] * B[0] + A[3] * B[3] + A[6] * B[6],
            A[0] * B[1] + A[3] * B[4] + A[6] * B[7],
            A[0] * B[2] + A[3] * B[5] + A[6] * B[8],
            A[1] * B[0] + A[4] * B[3] + A[7] * B[6],
            A[1] * B[1] + A[4] * B[4] + A[7] * B[7],
            A[1] * B[2] + A[4] * B[5] + A[7] * B[8],
            A[2] * B[0] + A[5] * B[3] + A[8] * B[6],
            A[2] * B[1] + A[5] * B[4] + A[8] * B[7],
            A[2] * B[2] + A[5] * B[5] + A[8] * B[8])


@njit(cache=True, error_model="numpy")
def rot(g, k):
    """The rotation block of g[k] (g: (N, 4, 4))."""
    return (g[k, 0, 0], g[k, 0, 1], g[k, 0, 2],
            g[k, 1, 0], g[k, 1, 1], g[k, 1, 2],
            g[k, 2, 0], g[k, 2, 1], g[k, 2, 2])


@njit(cache=True, error_model="numpy")
def pos(g, k):
    """The position (m, NED) of configuration k of a stack ``g`` (M, 4, 4), as a tuple."""
    return (g[k, 0, 3], g[k, 1, 3], g[k, 2, 3])


@njit(cache=True, error_model="numpy")
def vec(x, k, j):
    """x[k, j:j+3] as a tuple."""
    return (x[k, j], x[k, j + 1], x[k, j + 2])


@njit(cache=True, error_model="numpy")
def store(out, k, R, p):
    """out[k] = [[R, p], [0, 1]]."""
    for i in range(3):
        out[k, i, 0] = R[3 * i]
        out[k, i, 1] = R[3 * i + 1]
        out[k, i, 2] = R[3 * i + 2]
        out[k, i, 3] = p[i]
        out[k, 3, i] = 0.0
    out[k, 3, 3] = 1.0


@njit(cache=True, error_model="numpy")
def jl(w, x, b, c):
    """(I + b W + c W^2) x, W = hat(w): the SO(3) left Jacobian (and V) applied to x."""
    wx = cross(w, x)
    wwx = cross(w, wx)
    return (x[0] + b * wx[0] + c * wwx[0], x[1] + b * wx[1] + c * wwx[1], x[2] + b * wx[2] + c * wwx[2])


@njit(cache=True, error_model="numpy")
def jli(w, x, d):
    """(I - W/2 + d W^2) x: the inverse left Jacobian (V^-1) applied to x."""
    wx = cross(w, x)
    wwx = cross(w, wx)
    return (x[0] - 0.5 * wx[0] + d * wwx[0], x[1] - 0.5 * wx[1] + d * wwx[1], x[2] - 0.5 * wx[2] + d * wwx[2])


@njit(cache=True, error_model="numpy")
def q_apply(w, v, y):
    """Q(w, v) y, the coupling block of the SE(3) left Jacobian (Barfoot eq. 7.86):
    Q = P/2 + c1 (WP + PW + WPW) + c2 (W^2 P + P W^2 - 3 WPW) + c3 (WPW W + W WPW),
    W = hat(w), P = hat(v)."""
    c1, c2, c3 = coef_q(norm(w))
    Py = cross(v, y)
    Wy = cross(w, y)
    WPy = cross(w, Py)
    PWy = cross(v, Wy)
    WPWy = cross(w, PWy)
    WWPy = cross(w, WPy)
    PWWy = cross(v, cross(w, Wy))
    WPWWy = cross(w, cross(v, cross(w, Wy)))
    WWPWy = cross(w, WPWy)
    return (0.5 * Py[0] + c1 * (WPy[0] + PWy[0] + WPWy[0]) + c2 * (WWPy[0] + PWWy[0] - 3.0 * WPWy[0])
            + c3 * (WPWWy[0] + WWPWy[0]),
            0.5 * Py[1] + c1 * (WPy[1] + PWy[1] + WPWy[1]) + c2 * (WWPy[1] + PWWy[1] - 3.0 * WPWy[1])
            + c3 * (WPWWy[1] + WWPWy[1]),
            0.5 * Py[2] + c1 * (WPy[2] + PWy[2] + WPWy[2]) + c2 * (WWPy[2] + PWWy[2] - 3.0 * WPWy[2])
            + c3 * (WPWWy[2] + WWPWy[2]))


@njit(cache=True, error_model="numpy")
def so3_log(R):
    """The rotation vector (rad, tuple of 3) of R given as 9 row-major entries; the branch near pi recovers the axis from the symmetric part. Raises nothing (NaN in, NaN out)."""
    ax = (0.5 * (R[7] - R[5]), 0.5 * (R[2] - R[6]), 0.5 * (R[3] - R[1]))
    s = norm(ax)
    cth = 0.5 * (R[0] + R[4] + R[8] - 1.0)
    th = math.atan2(s, cth)
    if th <= NEAR_PI:
        a = coef_a(th)
        return (ax[0] / a, ax[1] / a, ax[2] / a)
    # near pi: the axis from the symmetric part S = (R + R^T)/2 - cos(th) I
    s00, s11, s22 = R[0] - cth, R[4] - cth, R[8] - cth
    j = 0
    sjj = s00
    if s11 > sjj:
        j, sjj = 1, s11
    if s22 > sjj:
        j, sjj = 2, s22
    if j == 0:
        col = (s00, 0.5 * (R[3] + R[1]), 0.5 * (R[6] + R[2]))
    elif j == 1:
        col = (0.5 * (R[1] + R[3]), s11, 0.5 * (R[7] + R[5]))
    else:
        col = (0.5 * (R[2] + R[6]), 0.5 * (R[5] + R[7]), s22)
    den = math.sqrt(max((1.0 - cth) * sjj, 1e-300))
    f = th / den
    if dot(col, ax) < 0:
        f = -f
    return (f * col[0], f * col[1], f * col[2])


@njit(cache=True, error_model="numpy")
def se3_log(R, p):
    """log((R, p))^vee = (w, V(w)^-1 p)."""
    w = so3_log(R)
    d = coef_d(norm(w))
    return w, jli(w, p, d)


@njit(cache=True, error_model="numpy")
def se3_exp(w, v):
    """exp((w, v)^) = (I + a W + b W^2, (I + b W + c W^2) v)."""
    a, b, c = coef_abc(norm(w))
    w0, w1, w2 = w
    R = (1.0 - b * (w1 * w1 + w2 * w2), -a * w2 + b * w0 * w1, a * w1 + b * w0 * w2,
         a * w2 + b * w0 * w1, 1.0 - b * (w0 * w0 + w2 * w2), -a * w0 + b * w1 * w2,
         -a * w1 + b * w0 * w2, a * w0 + b * w1 * w2, 1.0 - b * (w0 * w0 + w1 * w1))
    return R, jl(w, v, b, c)


@njit(cache=True, error_model="numpy")
def ad_inv(R, p, w, v):
    """Ad_{(R, p)^-1} (w, v) = (R^T w, (-R^T p) x R^T w + R^T v)."""
    Rw = mtv(R, w)
    q = mtv(R, p)
    qxRw = cross(q, Rw)
    Rv = mtv(R, v)
    return Rw, (Rv[0] - qxRw[0], Rv[1] - qxRw[1], Rv[2] - qxRw[2])


@njit(cache=True, error_model="numpy")
def euler_cs(cf, sf, ct, st, cp, sp):
    """R_z(psi) R_y(theta) R_x(phi) from the cosines and sines of the three angles."""
    return (cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * st * cf,
            sp * ct, cp * cf + sp * st * sf, -cp * sf + sp * st * cf,
            -st, ct * sf, ct * cf)


@njit(cache=True, error_model="numpy")
def euler_R(phi, th, psi):
    """``Rz(psi) Ry(th) Rx(phi)`` (body -> NED, rad in) as 9 row-major entries."""
    return euler_cs(math.cos(phi), math.sin(phi), math.cos(th), math.sin(th), math.cos(psi), math.sin(psi))


# ------------------------------------------------------------------ kernels of the batched API
@njit(cache=True, error_model="numpy")
def so3_exp(w):
    """``exp(w^)``, Rodrigues: ``I + A W + B W^2`` as a 9-tuple."""
    return se3_exp(w, Z3)[0]


@njit(cache=True, error_model="numpy")
def so3_left_jacobian_apply(w, x):
    """``J_l(w) x = (I + B W + C W^2) x``."""
    b, c = coef_bc(norm(w))
    return jl(w, x, b, c)


@njit(cache=True, error_model="numpy")
def so3_left_jacobian_inv_apply(w, x):
    """``J_l(w)^-1 x = (I - W/2 + D W^2) x`` (valid for ``|w| < 2 pi``)."""
    return jli(w, x, coef_d(norm(w)))


@njit(cache=True, error_model="numpy")
def se3_inv(R, p):
    """``(R, p)^-1 = (R^T, -R^T p)``."""
    q = mtv(R, p)
    return (R[0], R[3], R[6], R[1], R[4], R[7], R[2], R[5], R[8]), (-q[0], -q[1], -q[2])


@njit(cache=True, error_model="numpy")
def ad(R, p, w, v):
    """``Ad_(R, p) (w, v) = (R w, p x R w + R v)``."""
    Rw = mv(R, w)
    pRw = cross(p, Rw)
    Rv = mv(R, v)
    return Rw, (Rv[0] + pRw[0], Rv[1] + pRw[1], Rv[2] + pRw[2])
