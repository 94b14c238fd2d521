"""One atmosphere per run: mean wind and a frozen, spatially coherent turbulence field for every aircraft.

Every 6-DOF aircraft of a run (and every ``fwformation vehicle`` process of the
same scenario) flies through the same air: :class:`Atmosphere` owns

* the **mean wind**: the scenario's constant NED wind ``wind_ned`` (m/s),
  optionally scaled with height by a shear profile (:class:`Shear`: the
  MIL-F-8785C / MIL-HDBK-1797 log law ``W(h) = W20 ln(h/z0)/ln(20 ft/z0)``
  from the wind at 20 ft, or a power law ``(h/h_ref)^p``) and optionally
  varying across the ground by a steady horizontal gradient (1/s);
* a **frozen turbulence field** (:class:`TurbulenceField`): an isotropic,
  divergence-free, Gaussian von Karman (default) or Dryden velocity field with
  MIL-F-8785C / MIL-HDBK-1797 intensities and scale lengths for the run's
  altitude and severity (:func:`mil_turbulence`) or explicit ones,
  synthesised once per run from the scenario's seed, advected with the mean
  wind (Taylor's hypothesis: the air at NED position ``x`` and time ``t``
  carries the gust of field point ``x - W_adv t``) and sampled at each
  aircraft's position every FDM step.

The field (docs/atmosphere.md has the statistics and the cost) is the sum of
two independent bands that split the spectrum smoothly around a wavenumber
``k_s`` (power ``w(k)`` below, ``1 - w(k)`` above, a cos^2 taper over a factor
of two):

* the **low band**, a sum of a few hundred random Fourier modes (log-spaced
  shells of wavenumber, random directions; each mode divergence-free with
  Gaussian amplitudes): exact at any separation (no box, no periodicity: the
  energy-containing scales are right however large the scale length),
  tabulated once on a coarse grid over the region the formation can reach
  (the reference path relative to the advected air, plus the formation's
  extent and a margin) and read by trilinear interpolation;
* the **high band**, a periodic 3-D FFT field on a fine cubic lattice (128^3
  points at 4 m by default), holding only wavelengths well inside its box, so
  its periodicity does not bias the statistics; the lattice is turned
  obliquely to the world axes, so a straight flight does not meet its
  periodic images along a lattice axis.

Below 2000 ft the MIL-spec components are not isotropic (the horizontal
components have the scale ``L_u``, the vertical one ``L_w = h``): then the
horizontal components come from one isotropic field of scale ``L_u`` and the
vertical one from another of scale ``L_w``, independent of it, as the spec
treats the components.

The compiled sampler (:func:`wind_at`, :func:`wind_update`) costs a few tens of
nanoseconds per aircraft and step; :mod:`fwformation.backends.jsbsim.lane` calls it
between the FDMs' ``run()``.

JSBSim (1.3.3) takes the result through ``atmosphere/wind-north|east|down-fps``
(its total wind is that plus its own turbulence, which is off in this mode).
Rotational gusts cannot be given to it: the aerodynamic rates are
``velocities/p-aero-rad_sec = p - p_turb`` with ``atmosphere/p|q|r-turb-rad_sec``
read-only properties that only its own turbulence models set, so the coherent
field is translational only (docs/atmosphere.md).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from fwformation import _kernel_cache  # noqa: F401  - before any @njit: one cache stamp for every kernel file
from fwformation.constants import FT_M

__all__ = [
    "FT", "KT", "SEVERITIES", "SPECTRA", "Shear", "TurbulenceParams", "mil_turbulence", "energy_spectrum",
    "TurbulenceField", "Atmosphere", "build_atmosphere", "field_parameters", "turbulence_params", "path_region", "jsbsim_turbulence_settings",
    "wind_at", "wind_update", "NO_FIELD", "VK_A",
]

log = logging.getLogger(__name__)

FT = FT_M  # m per ft (fwformation.constants; numba freezes it as a constant)
KT = 1852.0 / 3600.0  # m/s per knot
#: von Karman's constant a = Gamma(1/3) / (sqrt(pi) Gamma(5/6)) = 1.339: the longitudinal integral scale is L
VK_A = math.gamma(1.0 / 3.0) / (math.sqrt(math.pi) * math.gamma(5.0 / 6.0))
SPECTRA = ("von_karman", "dryden")

#: severity -> (wind speed at 20 ft, m/s; MIL-F-8785C Fig. 7 probability-of-exceedance curve):
#: light 15 kt / 1e-2, moderate 30 kt / 1e-3, severe 45 kt / 1e-5 (MIL-F-8785C 3.7.2; MIL-HDBK-1797 4.9)
SEVERITIES = {"light": (15.0 * KT, "1e-2"), "moderate": (30.0 * KT, "1e-3"), "severe": (45.0 * KT, "1e-5")}

#: MIL-F-8785C Figure 7 (medium / high altitude turbulence intensity sigma, ft/s, against altitude, ft), the
#: curves used here (the numbers as JSBSim's FGWinds tabulates the figure)
_POE_ALT_FT = (500.0, 1750.0, 3750.0, 7500.0, 15000.0, 25000.0, 35000.0, 45000.0, 55000.0, 65000.0, 75000.0, 80000.0)
_POE_SIGMA_FTPS = {
    "1e-2": (6.6, 6.9, 7.4, 6.7, 4.6, 2.7, 0.4, 0.0, 0.0, 0.0, 0.0, 0.0),
    "1e-3": (8.6, 9.6, 10.6, 10.1, 8.0, 6.6, 5.0, 4.2, 2.7, 0.0, 0.0, 0.0),
    "1e-5": (15.6, 17.6, 23.0, 23.6, 22.1, 20.0, 16.0, 15.1, 12.1, 7.9, 6.2, 5.1),
}
#: medium / high altitude scale lengths (above 2000 ft): von Karman 2500 ft, Dryden 1750 ft (MIL-F-8785C 3.7.2.1)
_HIGH_SCALE_FT = {"von_karman": 2500.0, "dryden": 1750.0}


# ------------------------------------------------------------------ the MIL-spec parameters
@dataclass(frozen=True)
class TurbulenceParams:
    """Intensities and isotropic-equivalent scale lengths of the turbulence.

    Attributes
    ----------
    sigma_h_mps, sigma_w_mps : float
        RMS of each horizontal component and of the vertical one, m/s.
    scale_h_m, scale_w_m : float
        The longitudinal integral scale (m) of the isotropic field the
        horizontal components come from, and of the one the vertical comes
        from (MIL-HDBK-1797's ``L_u`` and ``2 L_w``; MIL-F-8785C's ``L_u``, ``L_w``).
    spectrum : str
        ``von_karman`` or ``dryden``.
    """

    sigma_h_mps: float
    sigma_w_mps: float
    scale_h_m: float
    scale_w_m: float
    spectrum: str = "von_karman"

    @property
    def isotropic(self) -> bool:
        """True when one isotropic field carries all three components."""
        return self.sigma_h_mps == self.sigma_w_mps and self.scale_h_m == self.scale_w_m


def _poe_sigma_mps(alt_ft: float, curve: str) -> float:
    return float(np.interp(alt_ft, _POE_ALT_FT, _POE_SIGMA_FTPS[curve])) * FT


def _low_altitude(h_ft, w20):
    """(sigma_h, sigma_w, L_h, L_w) at h_ft <= 1000 ft (MIL-F-8785C Figs. 10-11), ft and m/s."""
    s = 0.177 + 0.000823 * h_ft
    sig_w = 0.1 * w20
    return sig_w / s ** 0.4, sig_w, h_ft / s ** 1.2, h_ft


def mil_turbulence(altitude_m: float, severity: str, spectrum: str = "von_karman") -> TurbulenceParams:
    """MIL-F-8785C / MIL-HDBK-1797 turbulence intensities and scale lengths at an altitude above ground.

    Below 1000 ft: ``sigma_w = 0.1 W20``, ``sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4``,
    ``L_u = h / (0.177 + 0.000823 h)^1.2``, ``L_w = h`` (h in ft, at least 10 ft); above
    2000 ft: ``sigma`` from the probability-of-exceedance curve of the severity, every scale 2500 ft
    (von Karman) or 1750 ft (Dryden); in between, linear in altitude between the two.

    Parameters
    ----------
    altitude_m : float
        Altitude above ground, m.
    severity : {"light", "moderate", "severe"}
    spectrum : {"von_karman", "dryden"}

    Returns
    -------
    TurbulenceParams
    """
    if severity not in SEVERITIES:
        raise ValueError(f"severity must be one of {', '.join(SEVERITIES)}, got {severity!r}")
    if spectrum not in SPECTRA:
        raise ValueError(f"spectrum must be one of {', '.join(SPECTRA)}, got {spectrum!r}")
    w20_ftps = SEVERITIES[severity][0] / FT
    curve = SEVERITIES[severity][1]
    h = max(altitude_m / FT, 10.0)
    high = (_poe_sigma_mps(max(h, 2000.0), curve) / FT,) * 2 + (_HIGH_SCALE_FT[spectrum],) * 2
    if h <= 1000.0:
        sh, sw, lh, lw = _low_altitude(h, w20_ftps)
    elif h >= 2000.0:
        sh, sw, lh, lw = high
    else:
        lo = _low_altitude(1000.0, w20_ftps)
        f = (h - 1000.0) / 1000.0
        sh, sw, lh, lw = (a + f * (b - a) for a, b in zip(lo, high))
    return TurbulenceParams(sh * FT, sw * FT, lh * FT, lw * FT, spectrum)


def energy_spectrum(k, scale_m: float, spectrum: str = "von_karman"):
    """The energy spectrum ``E(k)`` of an isotropic field with unit component variance, m^3/s^2 per m^2/s^2.

    ``int_0^inf E dk = 3/2``. Von Karman: ``C L (a L k)^4 / (1 + (a L k)^2)^(17/6)``, ``a = 1.339``;
    Dryden: ``(8 / pi) L (k L)^4 / (1 + (k L)^2)^3``, whose longitudinal correlation is ``exp(-r/L)``.
    ``L`` is the longitudinal integral scale in both.

    Parameters
    ----------
    k : array
        Wavenumber magnitudes, rad/m.
    scale_m : float
    spectrum : {"von_karman", "dryden"}
    """
    k = np.asarray(k, dtype=float)
    L = float(scale_m)
    if spectrum == "dryden":
        x = k * L
        return (8.0 / math.pi) * L * x ** 4 / (1.0 + x * x) ** 3
    from scipy.special import beta

    c = 1.5 * VK_A / (beta(2.5, 1.0 / 3.0) / 2.0)
    x = VK_A * L * k
    return c * L * x ** 4 / (1.0 + x * x) ** (17.0 / 6.0)


# ------------------------------------------------------------------ the mean wind
@dataclass(frozen=True)
class Shear:
    """The mean wind's profile with height above ground ``h``: horizontal wind ``W(h) = W_ref s(h)``.

    Attributes
    ----------
    model : {"none", "log", "power"}
        ``log``: ``s = ln(h/z0) / ln(h_ref/z0)`` (MIL-F-8785C 3.7.3, MIL-HDBK-1797: ``W20`` at
        ``h_ref`` = 20 ft, ``z0`` = 2 ft, or 0.15 ft for terminal flight phases), zero below z0;
        ``power``: ``s = (h/h_ref)^exponent``.
    z0_m, ref_height_m, exponent : float
    """

    model: str = "none"
    z0_m: float = 2.0 * FT
    ref_height_m: float = 20.0 * FT
    exponent: float = 1.0 / 7.0

    def factor(self, h_m):
        """``s(h)`` for heights above ground ``h_m`` (array), dimensionless."""
        h = np.asarray(h_m, dtype=float)
        if self.model == "log":
            return np.where(h > self.z0_m, np.log(np.maximum(h, self.z0_m) / self.z0_m), 0.0) / math.log(
                self.ref_height_m / self.z0_m)
        if self.model == "power":
            return (np.maximum(h, 0.0) / self.ref_height_m) ** self.exponent
        return np.ones_like(h)


# ------------------------------------------------------------------ the turbulence field
def _taper_low(k, k_split):
    """Power share of the low band: 1 below k_s/sqrt(2), 0 above k_s sqrt(2), cos^2 in log k between."""
    k = np.asarray(k, dtype=float)
    u = np.clip((np.log(np.maximum(k, 1e-300) / k_split) / math.log(2.0)) + 0.5, 0.0, 1.0)
    return np.cos(0.5 * math.pi * u) ** 2


def _rotation(a, b, c):
    ca, sa, cb, sb, cc, sc = math.cos(a), math.sin(a), math.cos(b), math.sin(b), math.cos(c), math.sin(c)
    rz = np.array([[cc, -sc, 0], [sc, cc, 0], [0, 0, 1.0]])
    ry = np.array([[cb, 0, sb], [0, 1.0, 0], [-sb, 0, cb]])
    rx = np.array([[1.0, 0, 0], [0, ca, -sa], [0, sa, ca]])
    return rz @ ry @ rx


#: the high band's lattice orientation in the world (fixed; oblique to every world axis)
HIGH_BAND_ROTATION = _rotation(0.61, 0.43, 0.37)


@dataclass
class TurbulenceField:
    """A frozen turbulence field in the advected air's coordinates (NED, m; values NED, m/s).

    Built by :meth:`synthesise`; :meth:`sample` gives its value at field points.

    Attributes
    ----------
    params : TurbulenceParams
    seed : int
    k_split : float
        The bands' split wavenumber, rad/m.
    modes_k, modes_a, modes_b : arrays, shape (M, 3)
        The low band: ``u(x) = sum_m a_m cos(k_m . x) + b_m sin(k_m . x)`` (m/s), every ``a_m, b_m``
        normal to ``k_m`` (zero in the components the mode's field does not carry).
    lo_origin, lo_spacing : arrays, shape (3,)
        The low band's grid: node ``(i, j, l)`` at ``lo_origin + (i, j, l) * lo_spacing``, m.
    lo : array, shape (nx, ny, nz, 3), float32
        The low band on that grid.
    hi_spacing : float
        The high band's lattice spacing, m (the lattice has ``hi.shape[0]`` points a side, periodic).
    hi : array, shape (n, n, n, 3), float32
        The high band's world components on the lattice, at lattice coordinates ``R^T x``
        (``R`` = :data:`HIGH_BAND_ROTATION`).
    variance_scale : float
        The factor that made the construction's ensemble variance exactly ``sigma^2`` (the energy
        above the lattice's Nyquist wavenumber is left out; this puts it back in the rest).
    """

    params: TurbulenceParams
    seed: int
    k_split: float
    modes_k: np.ndarray
    modes_a: np.ndarray
    modes_b: np.ndarray
    lo_origin: np.ndarray
    lo_spacing: np.ndarray
    lo: np.ndarray
    hi_spacing: float
    hi: np.ndarray
    variance_scale: float = 1.0
    info: dict = field(default_factory=dict)

    @classmethod
    def synthesise(cls, params: TurbulenceParams, seed: int, region_lo, region_hi, *, hi_points: int = 128,
                   hi_spacing_m: float | None = None, shells: int = 40,
                   max_grid_points: int = 4_000_000) -> "TurbulenceField":
        """Synthesise the field for a region of field points.

        Parameters
        ----------
        params : TurbulenceParams
        seed : int
            The run's seed: the same seed gives the same field bit for bit, another an independent one.
        region_lo, region_hi : array-like, shape (3,)
            Corners of the box (NED, m, field coordinates) the low band's grid must cover; outside it
            the low band is held at its value on the boundary.
        hi_points : int
            Points per side of the high band's lattice (a power of two is fastest).
        hi_spacing_m : float, optional
            Its spacing; default ``L_min / 16`` within 0.5-2 m.
        shells : int
            The low band's wavenumber shells (six modes each, per component field).
        max_grid_points : int
            The low band's grid is made coarser (with a log line) rather than hold more points.
        """
        from scipy import fft as sfft

        t0 = _now()
        p = params
        ss = np.random.SeedSequence([int(seed), 0x61746D6F])  # "atmo"
        rng_hi, rng_lo = (np.random.default_rng(s) for s in ss.spawn(2))
        fields = [(p.scale_h_m, p.sigma_h_mps, (0, 1, 2) if p.isotropic else (0, 1))]
        if not p.isotropic:
            fields.append((p.scale_w_m, p.sigma_w_mps, (2,)))
        lmin = min(f[0] for f in fields)
        d_hi = float(hi_spacing_m) if hi_spacing_m else min(2.0, max(lmin / 16.0, 0.5))
        n = int(hi_points)
        box = n * d_hi
        dk = 2.0 * math.pi / box
        k_split = 2.0 * math.sqrt(2.0) * dk  # the high band starts (taper) at 2 lattice steps of wavenumber
        k_top = k_split * math.sqrt(2.0)  # the low band ends here
        # ---------------- high band: one complex lattice spectrum per component field, world components
        kv = 2.0 * math.pi * np.fft.fftfreq(n, d_hi)
        spec_hat = np.zeros((3, n, n, n), dtype=np.complex64)
        R = np.ascontiguousarray(HIGH_BAND_ROTATION)
        var_hi = np.zeros(3)
        code = SPECTRA.index(p.spectrum)
        cnorm = 1.5 * VK_A / (_beta(2.5, 1.0 / 3.0) / 2.0)
        for scale, sigma, comps in fields:
            noise = rng_hi.standard_normal((6, n, n, n), dtype=np.float32)
            mask = np.zeros(3)
            mask[list(comps)] = 1.0
            s2 = _hi_lattice(kv, d_hi, noise, scale, code, cnorm, sigma, k_split, dk ** 3, R, mask, spec_hat)
            del noise
            # ensemble variance the lattice carries, per component: (2/3) sum amp^2 (P has trace 2)
            var_hi[list(comps)] += (2.0 / 3.0) * s2 * sigma ** 2
        hi = np.empty((n, n, n, 3), dtype=np.float32)
        for c in range(3):
            hi[..., c] = (math.sqrt(2.0) * n ** 3) * sfft.ifftn(spec_hat[c], workers=1, overwrite_x=True).real
        del spec_hat
        # ---------------- low band: random Fourier modes, tabulated on a grid over the region
        # per shell three orthogonal wavevectors (a random rotation) with two polarisations each, all of the
        # shell's energy share and random phases: every shell adds exactly isotropic variance, so each
        # realisation carries the spectrum's intensity in every component (only the phases and axes are random)
        ks, as_, bs = [], [], []
        var_lo = np.zeros(3)
        for scale, sigma, comps in fields:
            k_lo = 0.05 / (VK_A * scale)
            edges = np.geomspace(k_lo, k_top, shells + 1)
            fine = np.geomspace(k_lo, k_top, 64 * shells + 1)
            ef = _taper_low(fine, k_split) * energy_spectrum(fine, scale, p.spectrum)
            cum = np.concatenate([[0.0], np.cumsum(0.5 * (ef[1:] + ef[:-1]) * np.diff(fine))])
            shell_e = np.diff(np.interp(edges, fine, cum))
            mask = np.zeros(3)
            mask[list(comps)] = 1.0
            for s in range(shells):
                rot = _random_rotation(rng_lo)
                kmag = math.exp(rng_lo.uniform(math.log(edges[s]), math.log(edges[s + 1])))
                amp = 2.0 * sigma * math.sqrt(shell_e[s] / 6.0)  # 6 modes; cos amplitude A: A^2/2 = 2 s^2
                for ax in range(3):
                    d = rot[:, ax]
                    for pol in (rot[:, (ax + 1) % 3], rot[:, (ax + 2) % 3]):
                        phi = rng_lo.uniform(0.0, 2.0 * math.pi)
                        ks.append(kmag * d)
                        as_.append(amp * math.cos(phi) * pol * mask)
                        bs.append(-amp * math.sin(phi) * pol * mask)
            var_lo[list(comps)] += (2.0 / 3.0) * float(shell_e.sum()) * sigma ** 2
        modes_k, modes_a, modes_b = np.array(ks), np.array(as_), np.array(bs)
        target = np.array([p.sigma_h_mps ** 2, p.sigma_h_mps ** 2, p.sigma_w_mps ** 2])
        have = var_hi + var_lo
        scale_c = np.sqrt(target / np.where(have > 0, have, 1.0))
        # one factor per component (the horizontal two share theirs)
        hi *= scale_c.astype(np.float32)
        modes_a *= scale_c
        modes_b *= scale_c
        lo_spacing = math.pi / (3.0 * k_top)  # 6 nodes per wavelength at the top of the low band (its share is 0 there)
        lo_r, hi_r = np.asarray(region_lo, dtype=float), np.asarray(region_hi, dtype=float)
        ext = np.maximum(hi_r - lo_r, 0.0)
        while True:
            shape = tuple(int(math.ceil(e / lo_spacing)) + 2 for e in ext)
            if shape[0] * shape[1] * shape[2] <= max_grid_points:
                break
            lo_spacing *= 1.25
        if lo_spacing > math.pi / (3.0 * k_top) * 1.01:
            log.warning("turbulence: the region %s m needs a coarser low-band grid (%.1f m instead of %.1f m); "
                        "wavelengths near %.0f m are smoothed", np.round(ext), lo_spacing, math.pi / (3.0 * k_top),
                        2 * math.pi / k_top)
        origin = lo_r - 0.5 * (np.array(shape) - 1) * lo_spacing + 0.5 * ext
        lo = np.zeros(shape + (3,), dtype=np.float32)
        _fill_modes_grid(modes_k, modes_a, modes_b, origin, lo_spacing, lo)
        info = {"synthesis_s": _now() - t0, "hi_box_m": box, "lo_grid": shape, "modes": len(modes_k),
                "variance_scale": scale_c.tolist(), "hi_variance_share": (var_hi / np.maximum(have, 1e-300)).tolist()}
        log.info("turbulence field (%s, seed %d): %d modes on a %s grid at %.1f m, high band %d^3 at %.2f m "
                 "(box %.0f m), %.2f s", p.spectrum, seed, len(modes_k), shape, lo_spacing, n, d_hi, box,
                 info["synthesis_s"])
        return cls(p, int(seed), k_split, modes_k, modes_a, modes_b, origin, np.full(3, lo_spacing), lo, d_hi, hi,
                   float(scale_c[0]), info)

    def sample(self, points, direct: bool = False) -> np.ndarray:
        """The field at field points ``points`` (P, 3) (NED, m): (P, 3) m/s.

        ``direct=True`` evaluates the low band's modes at the points instead of the grid (for checks).
        """
        pts = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 3))
        out = np.empty_like(pts)
        par = np.zeros(NPAR)
        self._pack(par)
        _sample_points(par, self.lo, self.hi, pts, out, direct)
        if direct:
            out += _modes_at(self.modes_k, self.modes_a, self.modes_b, pts)
        return out

    def _pack(self, par):
        par[P_TURB] = 1.0
        par[P_LO_O:P_LO_O + 3] = self.lo_origin
        par[P_LO_D:P_LO_D + 3] = self.lo_spacing
        par[P_HI_R:P_HI_R + 9] = HIGH_BAND_ROTATION.ravel()
        par[P_HI_D] = self.hi_spacing


def _now():
    import time

    return time.perf_counter()


def _fill_modes_grid(k, a, b, origin, d, out):
    """``out[i, j, l] = sum_m a_m cos(k_m . x) + b_m sin(k_m . x)`` on the grid ``origin + (i, j, l) d``,
    each mode pre-emphasised for the trilinear read-out as the high band's lattice is (``_hi_lattice``)."""
    t = np.prod((2.0 + np.cos(k * d)) / 3.0, axis=1)
    a = a / np.sqrt(t)[:, None]
    b = b / np.sqrt(t)[:, None]
    tabs = []
    for ax, n in enumerate(out.shape[:3]):
        ph = np.outer(origin[ax] + d * np.arange(n), k[:, ax])  # (n, M)
        tabs += [np.ascontiguousarray(np.cos(ph)), np.ascontiguousarray(np.sin(ph))]
    _fill_kernel(*tabs, np.ascontiguousarray(a.T), np.ascontiguousarray(b.T), out)


@njit(cache=True, fastmath=True)
def _fill_kernel(cx, sx, cy, sy, cz, sz, a, b, out):
    """The grid sum with separable phasors ``e^{i k.x} = e^{i kx x} e^{i ky y} e^{i kz z}``, modes innermost."""
    nx, ny, nz, m = out.shape[0], out.shape[1], out.shape[2], cx.shape[1]
    pr = np.empty(m)
    pi = np.empty(m)
    for i in range(nx):
        for j in range(ny):
            for q in range(m):
                pr[q] = cx[i, q] * cy[j, q] - sx[i, q] * sy[j, q]
                pi[q] = sx[i, q] * cy[j, q] + cx[i, q] * sy[j, q]
            for l in range(nz):
                s0 = 0.0
                s1 = 0.0
                s2 = 0.0
                for q in range(m):
                    c = pr[q] * cz[l, q] - pi[q] * sz[l, q]
                    s = pi[q] * cz[l, q] + pr[q] * sz[l, q]
                    s0 += a[0, q] * c + b[0, q] * s
                    s1 += a[1, q] * c + b[1, q] * s
                    s2 += a[2, q] * c + b[2, q] * s
                out[i, j, l, 0] = s0
                out[i, j, l, 1] = s1
                out[i, j, l, 2] = s2


def _beta(a, b):
    return math.gamma(a) * math.gamma(b) / math.gamma(a + b)


@njit(cache=True, error_model="numpy")
def _energy(k, scale, code, cnorm):
    """energy_spectrum for one wavenumber (code 0 von Karman, 1 Dryden; cnorm: von Karman's constant C)."""
    if code == 1:
        x = k * scale
        return (8.0 / math.pi) * scale * x ** 4 / (1.0 + x * x) ** 3
    x = 1.3389852790652796 * scale * k
    return cnorm * scale * x ** 4 / (1.0 + x * x) ** (17.0 / 6.0)


@njit(cache=True, error_model="numpy")
def _taper_one(k, k_split):
    u = min(max(math.log(k / k_split) / math.log(2.0) + 0.5, 0.0), 1.0)
    c = math.cos(0.5 * math.pi * u)
    return c * c


@njit(cache=True, error_model="numpy")
def _hi_lattice(kv, d, noise, scale, code, cnorm, sigma, k_split, dk3, R, mask, out):
    """Add one component field's high band to the lattice spectrum ``out`` (3, n, n, n), world components.

    Every lattice wavevector k gets the amplitude ``sqrt((1 - w(k)) E(k) / (4 pi k^2) dk^3)`` (times
    ``sigma``) on a random complex vector normal to k (from the Gaussian ``noise`` (6, n, n, n)),
    normalised to ``|.|^2 = 2`` (its mean): each lattice point carries exactly its share of the
    spectrum. Returns ``sum amp^2`` (unit sigma).
    """
    n = kv.shape[0]
    total = 0.0
    for i in range(n):
        for j in range(n):
            for l in range(n):
                kx, ky, kz = kv[i], kv[j], kv[l]
                k2 = kx * kx + ky * ky + kz * kz
                if k2 == 0.0:
                    continue
                k = math.sqrt(k2)
                a2 = (1.0 - _taper_one(k, k_split)) * _energy(k, scale, code, cnorm) / (4.0 * math.pi * k2) * dk3
                if a2 <= 0.0:
                    continue
                total += a2
                xr, yr, zr = noise[0, i, j, l], noise[1, i, j, l], noise[2, i, j, l]
                xi, yi, zi = noise[3, i, j, l], noise[4, i, j, l], noise[5, i, j, l]
                dr = (kx * xr + ky * yr + kz * zr) / k2
                di = (kx * xi + ky * yi + kz * zi) / k2
                xr, yr, zr = xr - kx * dr, yr - ky * dr, zr - kz * dr
                xi, yi, zi = xi - kx * di, yi - ky * di, zi - kz * di
                nn = math.sqrt(xr * xr + yr * yr + zr * zr + xi * xi + yi * yi + zi * zi)
                if nn < 1e-30:
                    continue
                # pre-emphasis for the trilinear read-out: it passes on average the power fraction
                # prod_axis (2 + cos(k_a d)) / 3 of a lattice wave (d: the spacing); dividing by it here
                # makes the interpolated field's mean power per wave the spectrum's
                tx = (2.0 + math.cos(kx * d)) / 3.0
                ty = (2.0 + math.cos(ky * d)) / 3.0
                tz = (2.0 + math.cos(kz * d)) / 3.0
                g = math.sqrt(2.0 * a2 / (tx * ty * tz)) * sigma / nn
                for c in range(3):
                    if mask[c] != 0.0:
                        re = g * (R[c, 0] * xr + R[c, 1] * yr + R[c, 2] * zr)
                        im = g * (R[c, 0] * xi + R[c, 1] * yi + R[c, 2] * zi)
                        out[c, i, j, l] += complex(re, im)
    return total


def _random_rotation(rng):
    """A uniformly random rotation matrix (QR of a Gaussian matrix, signs fixed, det +1)."""
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


@njit(cache=True, error_model="numpy")
def _modes_at(k, a, b, pts):
    """The low band's modes summed at points (P, 3) directly: (P, 3)."""
    out = np.zeros((pts.shape[0], 3))
    for q in range(pts.shape[0]):
        x, y, z = pts[q, 0], pts[q, 1], pts[q, 2]
        s0 = s1 = s2 = 0.0
        for m in range(k.shape[0]):
            ph = k[m, 0] * x + k[m, 1] * y + k[m, 2] * z
            c, s = math.cos(ph), math.sin(ph)
            s0 += a[m, 0] * c + b[m, 0] * s
            s1 += a[m, 1] * c + b[m, 1] * s
            s2 += a[m, 2] * c + b[m, 2] * s
        out[q, 0], out[q, 1], out[q, 2] = s0, s1, s2
    return out


# ------------------------------------------------------------------ the compiled sampler
# the parameter vector of the compiled sampler (float64):
P_W, P_SHEAR, P_Z0, P_HREF, P_EXP, P_LOGDEN, P_G, P_GO, P_ADV, P_TURB, P_LO_O, P_LO_D, P_HI_R, P_HI_D, P_CLAMP, \
    P_ACTIVE, P_ORIGIN = 0, 3, 4, 5, 6, 7, 8, 12, 14, 17, 18, 21, 24, 33, 34, 35, 36
NPAR = 42  # P_ORIGIN: lat0, lon0 (rad), sin lat0, cos lat0, sin lon0, cos lon0 (set_origin)
#: the grids the compiled sampler takes when there is no turbulence (never read)
NO_FIELD = np.zeros((2, 2, 2, 3), dtype=np.float32)


@njit(cache=True, inline="always", error_model="numpy")
def _lo_value(par, lo, x, y, z):
    """The low band at field point (x, y, z) by trilinear interpolation on its grid (held at the boundary
    outside, counted in ``par[P_CLAMP]``)."""
    nx, ny, nz = lo.shape[0], lo.shape[1], lo.shape[2]
    fx = (x - par[P_LO_O]) / par[P_LO_D]
    fy = (y - par[P_LO_O + 1]) / par[P_LO_D + 1]
    fz = (z - par[P_LO_O + 2]) / par[P_LO_D + 2]
    top_x, top_y, top_z = nx - 1.000001, ny - 1.000001, nz - 1.000001
    if fx < 0.0 or fy < 0.0 or fz < 0.0 or fx > top_x or fy > top_y or fz > top_z:
        par[P_CLAMP] += 1.0
        fx = min(max(fx, 0.0), top_x)
        fy = min(max(fy, 0.0), top_y)
        fz = min(max(fz, 0.0), top_z)
    i, j, l = int(fx), int(fy), int(fz)
    return _corners(lo, i, i + 1, j, j + 1, l, l + 1, fx - i, fy - j, fz - l)


@njit(cache=True, inline="always", error_model="numpy")
def _corners(g, i, i1, j, j1, l, l1, u, v, w):
    """Trilinear interpolation of the three components of grid ``g`` in the cell (i..i1, j..j1, l..l1)."""
    u0, v0, w0 = 1.0 - u, 1.0 - v, 1.0 - w
    a = u0 * v0 * w0
    b = u0 * v0 * w
    c = u0 * v * w0
    d = u0 * v * w
    e = u * v0 * w0
    f = u * v0 * w
    gg = u * v * w0
    h = u * v * w
    r0 = (a * g[i, j, l, 0] + b * g[i, j, l1, 0] + c * g[i, j1, l, 0] + d * g[i, j1, l1, 0]
          + e * g[i1, j, l, 0] + f * g[i1, j, l1, 0] + gg * g[i1, j1, l, 0] + h * g[i1, j1, l1, 0])
    r1 = (a * g[i, j, l, 1] + b * g[i, j, l1, 1] + c * g[i, j1, l, 1] + d * g[i, j1, l1, 1]
          + e * g[i1, j, l, 1] + f * g[i1, j, l1, 1] + gg * g[i1, j1, l, 1] + h * g[i1, j1, l1, 1])
    r2 = (a * g[i, j, l, 2] + b * g[i, j, l1, 2] + c * g[i, j1, l, 2] + d * g[i, j1, l1, 2]
          + e * g[i1, j, l, 2] + f * g[i1, j, l1, 2] + gg * g[i1, j1, l, 2] + h * g[i1, j1, l1, 2])
    return r0, r1, r2


@njit(cache=True, inline="always", error_model="numpy")
def _field_value(par, lo, hi, x, y, z):
    """The turbulence at field point (x, y, z): low band (clamped grid) + high band (periodic lattice)."""
    a0, a1, a2 = _lo_value(par, lo, x, y, z)
    d = par[P_HI_D]
    n = hi.shape[0]
    r = P_HI_R
    # lattice coordinates R^T x, in lattice steps, wrapped into [0, n)
    gx = (par[r] * x + par[r + 3] * y + par[r + 6] * z) / d
    gy = (par[r + 1] * x + par[r + 4] * y + par[r + 7] * z) / d
    gz = (par[r + 2] * x + par[r + 5] * y + par[r + 8] * z) / d
    fx, fy, fz = math.floor(gx), math.floor(gy), math.floor(gz)
    u, v, w = gx - fx, gy - fy, gz - fz
    if n & (n - 1) == 0:  # a power of two (the default 128): the same wrap by a mask, without three divisions
        msk = n - 1
        i, j, l = int(fx) & msk, int(fy) & msk, int(fz) & msk
        i1, j1, l1 = (i + 1) & msk, (j + 1) & msk, (l + 1) & msk
    else:
        i, j, l = int(fx) % n, int(fy) % n, int(fz) % n
        i1 = i + 1 if i + 1 < n else 0
        j1 = j + 1 if j + 1 < n else 0
        l1 = l + 1 if l + 1 < n else 0
    b0, b1, b2 = _corners(hi, i, i1, j, j1, l, l1, u, v, w)
    return a0 + b0, a1 + b1, a2 + b2


@njit(cache=True, error_model="numpy")
def _sample_lo(par, lo, x, y, z, out, q):
    out[q, 0], out[q, 1], out[q, 2] = _lo_value(par, lo, x, y, z)


@njit(cache=True, error_model="numpy")
def _sample_field(par, lo, hi, x, y, z, out, q):
    """The turbulence at field point (x, y, z) into ``out[q]``."""
    out[q, 0], out[q, 1], out[q, 2] = _field_value(par, lo, hi, x, y, z)


@njit(cache=True, error_model="numpy")
def _sample_points(par, lo, hi, pts, out, high_only):
    """The field (or with ``high_only`` its high band alone) at points (P, 3) into ``out``."""
    for q in range(pts.shape[0]):
        x, y, z = pts[q, 0], pts[q, 1], pts[q, 2]
        u0, u1, u2 = _field_value(par, lo, hi, x, y, z)
        if high_only:
            l0, l1, l2 = _lo_value(par, lo, x, y, z)
            u0, u1, u2 = u0 - l0, u1 - l1, u2 - l2
        out[q, 0], out[q, 1], out[q, 2] = u0, u1, u2


@njit(cache=True, inline="always", error_model="numpy")
def _wind_value(par, lo, hi, x, y, z, t):
    s = 1.0
    model = par[P_SHEAR]
    if model != 0.0:
        h = -z
        if model == 1.0:
            s = math.log(h / par[P_Z0]) / par[P_LOGDEN] if h > par[P_Z0] else 0.0
        else:
            s = (h / par[P_HREF]) ** par[P_EXP] if h > 0.0 else 0.0
    dn = x - par[P_GO]
    de = y - par[P_GO + 1]
    wn = par[P_W] * s + par[P_G] * dn + par[P_G + 1] * de
    we = par[P_W + 1] * s + par[P_G + 2] * dn + par[P_G + 3] * de
    wd = par[P_W + 2]
    if par[P_TURB] != 0.0:
        t0, t1, t2 = _field_value(par, lo, hi, x - par[P_ADV] * t, y - par[P_ADV + 1] * t, z - par[P_ADV + 2] * t)
        return wn + t0, we + t1, wd + t2
    return wn, we, wd


@njit(cache=True, error_model="numpy")
def wind_at(par, lo, hi, x, y, z, t, out, q):
    """The wind (NED, m/s) at NED position (x, y, z) m and time t s into ``out[q, :]``.

    Mean wind (shear with the height ``-z`` above the sea-level ground, horizontal gradient) plus,
    when ``par`` says so, the turbulence at the advected field point ``x - W_adv t``.
    """
    out[q, 0], out[q, 1], out[q, 2] = _wind_value(par, lo, hi, x, y, z, t)


_WGS84_A = 6378137.0
_WGS84_E2 = (1.0 / 298.257223563) * (2.0 - 1.0 / 298.257223563)


@njit(cache=True, inline="always", error_model="numpy")
def _sin_cos_near(a, a0, s0, c0):
    """sin(a), cos(a) from those of a0: a 7th-order series in the offset (exact to rounding within
    0.002 rad, 12 km here; libm beyond), four times cheaper than two libm calls."""
    d = a - a0
    if abs(d) > 2e-3:
        return math.sin(a), math.cos(a)
    d2 = d * d
    sd = d * (1.0 - d2 / 6.0 * (1.0 - d2 / 20.0 * (1.0 - d2 / 42.0)))
    cd = 1.0 - d2 / 2.0 * (1.0 - d2 / 12.0 * (1.0 - d2 / 30.0 * (1.0 - d2 / 56.0)))
    return s0 * cd + c0 * sd, c0 * cd - s0 * sd


@njit(cache=True, error_model="numpy")
def wind_update(par, lo, hi, raw, c_lat, c_lon, c_h, origin_ecef, ecef_to_ned, t, out_fps):
    """The wind at every aircraft of a property read-out ``raw`` (M, R) at time ``t``: ``out_fps`` (M, 3), ft/s.

    Positions go geodetic -> WGS-84 ECEF -> NED about the origin, as
    :func:`fwformation.backends.jsbsim.kernels.assemble_state` does (the sines and cosines from the origin's,
    :func:`Atmosphere.set_origin`).
    """
    o = P_ORIGIN
    for j in range(raw.shape[0]):
        lat, lon, hm = raw[j, c_lat], raw[j, c_lon], raw[j, c_h] * FT
        sl, cl = _sin_cos_near(lat, par[o], par[o + 2], par[o + 3])
        so, co = _sin_cos_near(lon, par[o + 1], par[o + 4], par[o + 5])
        nrad = _WGS84_A / math.sqrt(1.0 - _WGS84_E2 * sl * sl)
        ex = (nrad + hm) * cl * co - origin_ecef[0]
        ey = (nrad + hm) * cl * so - origin_ecef[1]
        ez = (nrad * (1.0 - _WGS84_E2) + hm) * sl - origin_ecef[2]
        x = ecef_to_ned[0, 0] * ex + ecef_to_ned[0, 1] * ey + ecef_to_ned[0, 2] * ez
        y = ecef_to_ned[1, 0] * ex + ecef_to_ned[1, 1] * ey + ecef_to_ned[1, 2] * ez
        z = ecef_to_ned[2, 0] * ex + ecef_to_ned[2, 1] * ey + ecef_to_ned[2, 2] * ez
        w0, w1, w2 = _wind_value(par, lo, hi, x, y, z, t)
        out_fps[j, 0] = w0 / FT
        out_fps[j, 1] = w1 / FT
        out_fps[j, 2] = w2 / FT


# ------------------------------------------------------------------ the atmosphere of a run
@dataclass
class Atmosphere:
    """The run's air: mean wind and (optionally) a frozen turbulence field advected with it.

    Attributes
    ----------
    wind_ned_mps : array, shape (3,)
        The scenario's wind: at the shear's reference height when there is shear, else everywhere.
    shear : Shear
    gradient_per_s : array, shape (2, 2)
        ``d(W_n, W_e)/d(N, E)``, 1/s, about ``gradient_origin_m`` (N, E).
    advection_mps : array, shape (3,)
        The velocity the turbulence is frozen in: the mean wind at the reference altitude.
    field : TurbulenceField or None
    """

    wind_ned_mps: np.ndarray
    shear: Shear = field(default_factory=Shear)
    gradient_per_s: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))
    gradient_origin_m: np.ndarray = field(default_factory=lambda: np.zeros(2))
    advection_mps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    field: TurbulenceField | None = None

    @property
    def varies(self) -> bool:
        """Whether the wind differs between places or times (then it is written every FDM step)."""
        return self.field is not None or self.shear.model != "none" or bool(np.any(self.gradient_per_s != 0))

    def packed(self):
        """``(par, lo, hi)``: what the compiled sampler :func:`wind_at` takes."""
        par = np.zeros(NPAR)
        par[P_W:P_W + 3] = self.wind_ned_mps
        sh = self.shear
        par[P_SHEAR] = {"none": 0.0, "log": 1.0, "power": 2.0}[sh.model]
        par[P_Z0], par[P_HREF], par[P_EXP] = sh.z0_m, sh.ref_height_m, sh.exponent
        par[P_LOGDEN] = math.log(sh.ref_height_m / sh.z0_m) if sh.z0_m > 0 else 1.0
        par[P_G:P_G + 4] = np.asarray(self.gradient_per_s, dtype=float).ravel()
        par[P_GO:P_GO + 2] = self.gradient_origin_m
        par[P_ADV:P_ADV + 3] = self.advection_mps
        par[P_ACTIVE] = 1.0 if self.varies else 0.0
        if self.field is None:
            return par, NO_FIELD, NO_FIELD
        self.field._pack(par)
        return par, self.field.lo, self.field.hi

    @staticmethod
    def set_origin(par, lat0_rad: float, lon0_rad: float) -> None:
        """Put the NED frame's origin (geodetic, rad) in a packed parameter vector for :func:`wind_update`."""
        par[P_ORIGIN:P_ORIGIN + 6] = (lat0_rad, lon0_rad, math.sin(lat0_rad), math.cos(lat0_rad),
                                      math.sin(lon0_rad), math.cos(lon0_rad))

    def mean_wind(self, points) -> np.ndarray:
        """The mean wind (NED, m/s) at NED points (P, 3)."""
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        if self.shear.model == "none" and not np.any(self.gradient_per_s):
            return np.broadcast_to(np.asarray(self.wind_ned_mps, dtype=float), pts.shape).copy()
        s = self.shear.factor(-pts[:, 2])
        d = pts[:, :2] - self.gradient_origin_m
        w = np.empty_like(pts)
        w[:, 0] = self.wind_ned_mps[0] * s + d @ self.gradient_per_s[0]
        w[:, 1] = self.wind_ned_mps[1] * s + d @ self.gradient_per_s[1]
        w[:, 2] = self.wind_ned_mps[2]
        return w

    def start_wind(self, position) -> np.ndarray:
        """The wind (NED, m/s, (3,)) an aircraft at NED ``position`` is trimmed in at t = 0: the mean wind,
        plus the gust there when there is turbulence (so it starts steady in the air around it, with no
        step of the gust at the first FDM step)."""
        p = np.asarray(position, dtype=float).reshape(1, 3)
        return (self.mean_wind(p) if self.field is None else self.wind(p, 0.0))[0]

    def wind(self, points, t_s) -> np.ndarray:
        """The wind (NED, m/s) at NED points (P, 3) at time ``t_s`` (scalar or (P,)), through the compiled sampler."""
        pts = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 3))
        ts = np.broadcast_to(np.asarray(t_s, dtype=float), (len(pts),))
        par, lo, hi = self.packed()
        out = np.empty_like(pts)
        for q in range(len(pts)):
            wind_at(par, lo, hi, pts[q, 0], pts[q, 1], pts[q, 2], ts[q], out, q)
        return out


def _reference_path(scn):
    """Times (T,) and positions (T, 3) of the reference over the run, every 0.5 s at most."""
    from fwformation.geometry.lie import se3_exp

    g = np.array(scn.reference.g0, dtype=float)
    dur = scn.duration_s
    step = min(0.5, dur / 50.0)
    ts = np.arange(0.0, dur + step, step)
    xis = scn.reference.twist(ts)
    pts = np.empty((len(ts), 3))
    for q in range(len(ts)):
        pts[q] = g[:3, 3]
        g = g @ se3_exp(step * xis[q])
    return ts, pts


def path_region(scn, advection_mps, margin_m: float = 150.0):
    """The box (lo, hi corners, NED m) of field points the formation can reach: the reference path
    relative to the advected air, widened by the formation's extent at t = 0 and ``margin_m``."""
    from fwformation.formation.ideal import initial_configurations

    ts, pts = _reference_path(scn)
    pts = pts - np.asarray(advection_mps, dtype=float) * ts[:, None]
    g0 = initial_configurations(scn)
    root = g0[scn.dag.root, :3, 3]
    extent = float(np.max(np.linalg.norm(g0[:, :3, 3] - root, axis=1))) if len(g0) > 1 else 0.0
    pad = extent + margin_m
    return pts.min(axis=0) - pad, pts.max(axis=0) + pad


def _reference_altitude_m(scn):
    """Mean, lowest and highest altitude (m) of the reference over the run."""
    hs = -_reference_path(scn)[1][:, 2]
    return float(np.mean(hs)), float(np.min(hs)), float(np.max(hs))


def scenario_turbulence(scn) -> tuple[TurbulenceParams | None, float]:
    """The turbulence a scenario's coherent field is built with, and the altitude (m) it is taken at: the
    reference's mean over the run (``(None, altitude)`` without turbulence)."""
    h_mean = _reference_altitude_m(scn)[0]
    return turbulence_params(scn.environment, h_mean), h_mean


def turbulence_params(env, altitude_m: float) -> TurbulenceParams | None:
    """The field's parameters from a scenario's environment at an altitude (None: no turbulence)."""
    if env.turbulence == "none":
        return None
    p = mil_turbulence(altitude_m, env.turbulence, env.spectrum)
    if env.sigma_mps is not None or env.scale_length_m is not None:
        sig = env.sigma_mps
        lam = env.scale_length_m
        if sig is not None and lam is not None:
            return TurbulenceParams(sig, sig, lam, lam, env.spectrum)
        if sig is not None:
            return TurbulenceParams(sig, sig, p.scale_h_m, p.scale_w_m, env.spectrum)
        return TurbulenceParams(p.sigma_h_mps, p.sigma_w_mps, lam, lam, env.spectrum)
    return p


def field_parameters(scn) -> TurbulenceParams | None:
    """The coherent field's parameters for a scenario (at its reference's mean altitude), or None
    (no turbulence, or ``turbulence_field: jsbsim``)."""
    env = scn.environment
    if env.turbulence == "none" or env.turbulence_field != "coherent":
        return None
    return turbulence_params(env, _reference_altitude_m(scn)[0])


def build_atmosphere(scn, **synth) -> Atmosphere:
    """The run's :class:`Atmosphere` from a validated scenario (its ``environment`` and ``seed``).

    The turbulence (``turbulence_field: coherent`` and a severity) takes the MIL-spec parameters at
    the reference path's mean altitude (a log line when the path's altitude range changes them by
    more than a fifth) and is frozen in the mean wind at that altitude; its low band covers
    :func:`path_region`. ``synth`` goes to :meth:`TurbulenceField.synthesise`.
    """
    env = scn.environment
    sh = env.shear
    shear = Shear(sh.model, sh.z0_m, sh.ref_height_m, sh.exponent)
    grad = np.asarray(env.wind_gradient_per_s, dtype=float).reshape(2, 2)
    atm = Atmosphere(np.asarray(env.wind_ned_mps, dtype=float), shear, grad,
                     np.asarray(scn.reference.g0[:2, 3], dtype=float))
    if env.turbulence == "none" or env.turbulence_field != "coherent":
        return atm
    h_mean, h_min, h_max = _reference_altitude_m(scn)
    ref = np.array([[scn.reference.g0[0, 3], scn.reference.g0[1, 3], -h_mean]])
    atm.advection_mps = atm.mean_wind(ref)[0]
    params = turbulence_params(env, h_mean)
    if env.sigma_mps is None and env.scale_length_m is None:
        lo_p, hi_p = mil_turbulence(max(h_min, 1.0), env.turbulence, env.spectrum), mil_turbulence(
            h_max, env.turbulence, env.spectrum)
        spread = max(abs(hi_p.scale_h_m - lo_p.scale_h_m) / params.scale_h_m,
                     abs(hi_p.sigma_h_mps - lo_p.sigma_h_mps) / params.sigma_h_mps)
        if spread > 0.2:
            log.info("turbulence: the reference flies %.0f-%.0f m; the field takes the MIL-spec values at its "
                     "mean altitude %.0f m (they vary by %.0f %% over that range)", h_min, h_max, h_mean, 100 * spread)
    lo, hi = path_region(scn, atm.advection_mps)
    atm.field = TurbulenceField.synthesise(params, scn.seed, lo, hi, **synth)
    return atm


#: JSBSim's Milspec settings per severity: (wind speed at 20 ft AGL, ft/s; its probability-of-exceedance index)
_JSBSIM_MILSPEC = {"light": (25.0, 3), "moderate": (50.0, 4), "severe": (75.0, 6)}


def jsbsim_turbulence_settings(env, seed: int, index: int) -> dict:
    """The JSBSim properties of its own (incoherent) Milspec turbulence for aircraft ``index``
    (``turbulence_field: jsbsim``): type 3 (MIL-F-8785C Dryden), the severity's wind at 20 ft and
    probability of exceedance, and a random seed drawn from the scenario's seed and the index."""
    if env.turbulence == "none":
        return {}
    w20_ftps, poe_index = _JSBSIM_MILSPEC[env.turbulence]
    rs = int(np.random.SeedSequence([int(seed), int(index), 0x6A736273]).generate_state(1)[0] % (2 ** 31 - 1))
    return {"atmosphere/turb-type": 3, "atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps": w20_ftps,
            "atmosphere/turbulence/milspec/severity": poe_index, "atmosphere/randomseed": rs}
