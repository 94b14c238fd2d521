"""The PI law with clamping anti-windup: the one implementation every inner loop uses.

Three loops close a PI on something: the JSBSim inner loops (``path`` and ``rate`` in
:mod:`fwformation.backends.jsbsim.autopilot`, compiled in :mod:`fwformation.backends.jsbsim.kernels`)
and the MAVLink streamer's airspeed-to-throttle loop (:class:`fwformation.io.throttle.ThrottleLoop`).
They all call :func:`pi_step` (the scalar kernel; compiled code calls it directly, Python code
through the same dispatcher) or :func:`pi_step_batch` (the same kernel over arrays). It lives in
``sim`` because that is the lowest layer both ``io`` and ``backends`` build on that is about flying
vehicles; it imports nothing of the package but the kernel cache.

The law, per element::

    u_free = ff + kp * err + ki * integ
    u      = clip(u_free, lo, hi)
    integ += err * dt      unless the output is saturated and err pushes it further out

so the integrator never winds up against a limit. ``NUMBA_DISABLE_JIT=1`` runs the same source as
Python.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from fwformation import _kernel_cache  # noqa: F401  - before any @njit: one cache stamp for every kernel file

__all__ = ["pi_step", "pi_step_batch"]


@njit(cache=True, error_model="numpy")
def pi_step(err, integ, kp, ki, dt, lo, hi, ff):
    """One PI step with clamping anti-windup (scalar).

    Parameters
    ----------
    err : float
        The error (command minus measurement), in the loop's own unit (m/s for the throttle loops,
        rad/s for the rate loops, g for the load-factor loop).
    integ : float
        The integrator's value before the step (unit of ``err`` times s).
    kp, ki : float
        Proportional gain (output per unit of ``err``) and integral gain (output per unit of
        ``integ``, i.e. per unit of ``err`` and per s).
    dt : float
        The step, s.
    lo, hi : float
        The output's range (``lo <= hi``), in the output's unit (a normalised surface or throttle).
    ff : float
        Feed-forward added before the clip, output unit.

    Returns
    -------
    (u, integ) : (float, float)
        The clipped output and the integrator after the step: ``integ + err * dt``, or ``integ``
        unchanged when the unclipped output is beyond ``hi`` with ``err > 0`` or below ``lo`` with
        ``err < 0``. Raises nothing; a NaN input gives a NaN output.
    """
    u_free = ff + kp * err + ki * integ
    u = min(max(u_free, lo), hi)
    grow = (u_free > hi and err > 0) or (u_free < lo and err < 0)
    if not grow:
        integ = integ + err * dt
    return u, integ


@njit(cache=True, error_model="numpy")
def _pi_batch(err, integ, kp, ki, dt, lo, hi, ff, u_out, integ_out):
    for j in range(err.shape[0]):
        u_out[j], integ_out[j] = pi_step(err[j], integ[j], kp[j], ki[j], dt, lo[j], hi[j], ff[j])


def pi_step_batch(err, integ, kp, ki, dt, lo, hi, ff=0.0):
    """:func:`pi_step` for M loops at once (numpy in, numpy out).

    Parameters
    ----------
    err, integ, kp, ki, lo, hi, ff : float or array, shape (M,)
        As in :func:`pi_step`, one element per loop; scalars are broadcast.
    dt : float
        The step, s (one for every loop).

    Returns
    -------
    (u, integ) : (ndarray, ndarray), shape (M,) each
        The clipped outputs and the new integrators (new arrays; the inputs are not written).

    Raises
    ------
    ValueError
        If the arrays do not broadcast to one shape of at most one dimension.
    """
    arrs = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (err, integ, kp, ki, lo, hi, ff)))
    shape = arrs[0].shape
    if len(shape) > 1:
        raise ValueError(f"pi_step_batch: the loops' arrays must be one-dimensional, got shape {shape}")
    flat = [np.ascontiguousarray(a.reshape(-1)) for a in arrs]
    u = np.empty(flat[0].shape[0])
    i_new = np.empty(flat[0].shape[0])
    e, i0, p, k, l, h, f = flat
    _pi_batch(e, i0, p, k, float(dt), l, h, f, u, i_new)
    return u.reshape(shape), i_new.reshape(shape)
