"""The one frame convention of fwformation, stated once.

World frame
    NED: x north, y east, z down, metres. Altitude is ``-z``.
Body / kinematic frame
    FRD: x forward (the nonholonomic velocity direction, ``v = (v_x, 0, 0)``,
    ``v_x > 0``), y right, z down.
Configurations
    ``g = (R, p)`` in SE(3): ``R`` maps body vectors to world vectors, ``p`` is
    the body origin in the world frame. Kinematics ``g_dot = g xi^`` (paper eq. 3).
Twists
    body-frame, ordered ``xi = (omega, v)`` as in the paper: ``omega = (p, q, r)``
    body rates in rad/s, ``v`` body velocity in m/s.
Euler angles
    the paper's phi-theta-psi sequence of eq. (7): ``R = Rz(psi) Ry(theta) Rx(phi)``
    (roll phi, pitch theta, yaw psi, radians), the aerospace 3-2-1 convention.
Units
    SI inside (m, s, rad, kg); degrees only at the YAML edge (keys named ``*_deg``)
    and in reports that say so.

The NED <-> geodetic helpers used by the 6-DOF and MAVLink edges live here too,
so no other module needs to know an ellipsoid.
"""

from __future__ import annotations

import math

import numpy as np

from fwformation.geometry.lie import check_matrices, check_vectors

__all__ = [
    "euler_to_R",
    "R_to_euler",
    "euler_to_quat",
    "quat_to_R",
    "WGS84_A_M",
    "WGS84_F",
    "geodetic_to_ecef",
    "ecef_to_ned_rotation",
    "ecef_to_ned",
    "ned_to_geodetic",
]


def euler_to_R(phi, theta, psi) -> np.ndarray:
    """``R = Rz(psi) Ry(theta) Rx(phi)`` (paper eq. 7); broadcasts, returns (..., 3, 3)."""
    phi, theta, psi = np.broadcast_arrays(
        np.asarray(phi, float), np.asarray(theta, float), np.asarray(psi, float)
    )
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    R = np.empty(phi.shape + (3, 3))
    R[..., 0, 0] = cp * ct
    R[..., 0, 1] = -sp * cf + cp * st * sf
    R[..., 0, 2] = sp * sf + cp * st * cf
    R[..., 1, 0] = sp * ct
    R[..., 1, 1] = cp * cf + sp * st * sf
    R[..., 1, 2] = -cp * sf + sp * st * cf
    R[..., 2, 0] = -st
    R[..., 2, 1] = ct * sf
    R[..., 2, 2] = ct * cf
    return R


def R_to_euler(R) -> np.ndarray:
    """Inverse of :func:`euler_to_R`: (..., 3, 3) -> (..., 3) as ``(phi, theta, psi)``.

    ``theta`` is in [-pi/2, pi/2]; ``phi, psi`` in (-pi, pi]. At ``theta = +-pi/2``
    only ``phi - psi`` (or ``phi + psi``) is defined; ``psi`` is then set to
    ``atan2(-R01, R11)`` with ``phi = 0``.
    """
    R = check_matrices(R, 3, "R")
    st = np.clip(-R[..., 2, 0], -1.0, 1.0)
    theta = np.arcsin(st)
    phi = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    psi = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    gimbal = np.hypot(R[..., 2, 1], R[..., 2, 2]) < 1e-9
    phi = np.where(gimbal, 0.0, phi)
    psi = np.where(gimbal, np.arctan2(-R[..., 0, 1], R[..., 1, 1]), psi)
    return np.stack([phi, theta, psi], axis=-1)


def euler_to_quat(phi: float, theta: float, psi: float) -> tuple:
    """(w, x, y, z) of ``R = Rz(psi) Ry(theta) Rx(phi)`` (body -> NED), as MAVLink wants it."""
    cf, sf = math.cos(phi / 2), math.sin(phi / 2)
    ct, st = math.cos(theta / 2), math.sin(theta / 2)
    cp, sp = math.cos(psi / 2), math.sin(psi / 2)
    return (cf * ct * cp + sf * st * sp, sf * ct * cp - cf * st * sp, cf * st * cp + sf * ct * sp, cf * ct * sp - sf * st * cp)


def quat_to_R(q) -> np.ndarray:
    """Body -> NED rotation of a MAVLink quaternion (w, x, y, z); normalised first."""
    w, x, y, z = (float(v) for v in q)
    s = math.sqrt(w * w + x * x + y * y + z * z)
    if not s > 0:
        raise ValueError("zero quaternion")
    w, x, y, z = w / s, x / s, y / s, z / s
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


# ------------------------------------------------------------- geodesy (WGS-84)
WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
_E2 = WGS84_F * (2.0 - WGS84_F)


def geodetic_to_ecef(lat_rad, lon_rad, alt_m) -> np.ndarray:
    """WGS-84 geodetic latitude, longitude (rad) and height (m) -> ECEF (..., 3) in m."""
    lat, lon, h = (np.asarray(a, float) for a in (lat_rad, lon_rad, alt_m))
    n = WGS84_A_M / np.sqrt(1.0 - _E2 * np.sin(lat) ** 2)
    return np.stack(
        [
            (n + h) * np.cos(lat) * np.cos(lon),
            (n + h) * np.cos(lat) * np.sin(lon),
            (n * (1.0 - _E2) + h) * np.sin(lat),
        ],
        axis=-1,
    )


def ecef_to_ned_rotation(lat_rad: float, lon_rad: float) -> np.ndarray:
    """The rotation whose rows are the N, E, D unit vectors in ECEF at (lat, lon)."""
    sl, cl = np.sin(lat_rad), np.cos(lat_rad)
    so, co = np.sin(lon_rad), np.cos(lon_rad)
    return np.array(
        [
            [-sl * co, -sl * so, cl],
            [-so, co, 0.0],
            [-cl * co, -cl * so, -sl],
        ]
    )


def ecef_to_ned(ecef_m, lat0_rad: float, lon0_rad: float, alt0_m: float) -> np.ndarray:
    """ECEF points (..., 3) -> NED coordinates (..., 3) about the reference point."""
    ecef_m = check_vectors(ecef_m, 3, "ecef_m")
    origin = geodetic_to_ecef(lat0_rad, lon0_rad, alt0_m)
    return (ecef_m - origin) @ ecef_to_ned_rotation(lat0_rad, lon0_rad).T


def ned_to_geodetic(ned_m, lat0_rad: float, lon0_rad: float, alt0_m: float) -> np.ndarray:
    """NED coordinates (..., 3) about a reference point -> (lat_rad, lon_rad, alt_m) (..., 3).

    Exact inverse of :func:`ecef_to_ned` (Bowring's iteration, converged to
    better than a millimetre for any height a UAV flies).
    """
    ned_m = check_vectors(ned_m, 3, "ned_m")
    origin = geodetic_to_ecef(lat0_rad, lon0_rad, alt0_m)
    ecef = origin + ned_m @ ecef_to_ned_rotation(lat0_rad, lon0_rad)
    x, y, z = ecef[..., 0], ecef[..., 1], ecef[..., 2]
    lon = np.arctan2(y, x)
    rho = np.hypot(x, y)
    lat = np.arctan2(z, rho * (1.0 - _E2))
    for _ in range(6):
        n = WGS84_A_M / np.sqrt(1.0 - _E2 * np.sin(lat) ** 2)
        h = rho / np.cos(lat) - n
        lat = np.arctan2(z, rho * (1.0 - _E2 * n / (n + h)))
    n = WGS84_A_M / np.sqrt(1.0 - _E2 * np.sin(lat) ** 2)
    h = rho / np.cos(lat) - n
    return np.stack([lat, lon, h], axis=-1)
