"""Scenario files: the only reader of YAML, and its validation.

YAML is read with PyYAML's safe loader (no tags, no objects); expressions are
compiled by :mod:`fwformation.config.reference` (interpreted, never executed). Every
problem raises :class:`ScenarioError` carrying the file, the dotted key path
(``agents[2].parents[0]``), a message and, where the parser knows it, the line.

The format (SI units; angles in degrees only in keys named ``*_deg``)::

    name: paper-5-helix
    duration: 60.0                 # s
    dt: 0.01                       # s, control (and kinematic integration) step
    seed: 0
    reference:                     # the root's body twist
      v: 20.0                      # m/s, number or expression in t
      omega: [0.0, 0.02, 0.1]      # rad/s, numbers or expressions in t
      # or: segments: [{until: 20, omega: [...], v: ...}, {omega: [...]}]
      initial: {position: [0, 0, -100], euler_deg: [0, 0, 90]}
    controller: {kp: 0.5, ka: 1.0, virtual_parent_twist: exact, prti_feedforward: exact}
    limits:
      leader:   {alpha: 0.3, v: [18, 22]}    # rad/s, m/s
      follower: {alpha: 0.3, v: [14, 26]}
    agents:
      - {id: L, parents: []}
      - {id: F1, parents: [L], offset: [-20, -20, 0], phi_deg: 0,
         initial_error: {position: [5, -3, 2], euler_deg: [0, 5, -10],
                         position_sigma_m: 2.0, attitude_sigma_deg: [1, 1, 5]}}
      - {id: F3, parents: [F1, F2], weights: [0.5], offset: [-20, 0, 0]}

Optional ``links:`` and ``sensors:`` sections (the DAG's edges as radio links,
own-state estimates) are validated by :mod:`fwformation.config.links` and
:mod:`fwformation.config.sensors` (docs/links.md).

``initial_error``: ``position`` (NED, m) and ``euler_deg`` are fixed errors;
``position_sigma_m`` (per NED axis) and ``attitude_sigma_deg`` (per Euler
angle), each one number for every axis or a list of three, add zero-mean
Gaussian errors drawn from the scenario's ``seed`` (see
:func:`fwformation.formation.ideal.initial_errors`): the same seed gives the same
start on any machine.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import yaml

from fwformation.formation.control import Limits
from fwformation.geometry.frames import euler_to_R
from fwformation.geometry.lie import se3_from_rp
from fwformation.config.reference import ExpressionError, Reference, Segment, compile_expression
from fwformation.formation.topology import Dag, TopologyError, build_dag
from fwformation.errors import ScenarioError
from fwformation.config.userdata import NAME_MAX_LEN, check_id, clip
from fwformation.config.yamlread import BoundedLoader, InputFileError, LineList, LineMap, YamlLimitError, read_text

__all__ = [
    "ScenarioError",
    "BackendSpec",
    "EnvironmentSpec",
    "ShearSpec",
    "AgentSpec",
    "ControllerSpec",
    "Scenario",
    "load_scenario",
    "parse_scenario",
    "bundled_dir",
    "resolve_scenario_path",
]


# ------------------------------------------------------------ YAML with lines (fwformation.config.yamlread: the bounds)
_Map, _Seq, _Loader = LineMap, LineList, BoundedLoader

#: the largest scenario file read, unless raised (``--max-scenario-mb``)
MAX_SCENARIO_BYTES = 10_000_000
#: the largest magnitude any number in a scenario may have
MAX_MAGNITUDE = 1e9
#: the most control steps a run may have (duration / dt)
MAX_STEPS = 10**9
#: the largest seed (numpy's generators take any non-negative integer; this keeps it a 64-bit one)
MAX_SEED = 2**63 - 1


# -------------------------------------------------------------- data classes
@dataclass(frozen=True)
class AgentSpec:
    """One agent. For the root, ``parents`` is empty and the slot is the reference itself."""

    id: str
    parents: tuple = ()
    weights: tuple = ()  # lambda_1..lambda_{M-1} of Definition 2
    offset_m: tuple = (0.0, 0.0, 0.0)  # p_bar in the (virtual) parent's body frame, FRD
    phi_bar_rad: float = 0.0  # the free relative roll of Theorem 1
    attitude: str = "theorem1"  # or "identity" (Corollary 1)
    initial_position_error_m: tuple = (0.0, 0.0, 0.0)  # NED, added to the slot position
    initial_attitude_error_rad: tuple = (0.0, 0.0, 0.0)  # (phi, theta, psi), applied in the body frame
    limits: Limits | None = None  # per-agent override
    initial_position_sigma_m: tuple = (0.0, 0.0, 0.0)  # NED standard deviations of a seeded Gaussian error
    initial_attitude_sigma_rad: tuple = (0.0, 0.0, 0.0)  # per Euler angle, likewise
    aircraft: str | None = None  # per-agent airframe override of backend.aircraft (6-DOF backends)


@dataclass(frozen=True)
class ControllerSpec:
    """Gains and the choices between the paper's forms and the corrected ones."""

    kp: float = 0.5
    ka: float = 1.0
    virtual_parent_twist: str = "exact"  # or "linear" (the paper's Lemma 1)
    # the P-RTI slot twist xi_bar the paper's virtual-leader velocity leaves out: "exact" (the exact
    # time-varying ideal formation's, every DAG level, as the chord over each step: fwformation.formation.prti;
    # zero when the reference is constant), "ideal" (the rigid formation's slot rates: right at level 1
    # only, and first order in dt), "finite_difference" (of the R_bar the controller computes: feeds
    # parents' corrections down the DAG, unstable deeper than about 7 levels and noisy on 6-DOF
    # backends), or "none" (the paper)
    prti_feedforward: str = "exact"
    attitude_form: str = "atan2"  # or "paper" (Theorem 1's plain arctan)


@dataclass(frozen=True)
class BackendSpec:
    """The 6-DOF backends' settings (the kinematic backend ignores them)."""

    fdm_hz: float = 120.0  # JSBSim rate; the controller runs every fdm_hz * dt FDM steps
    aircraft: str = "aerosonde"  # a model in aircraft/ or a stock JSBSim airframe with gains there
    inner_loop: str = "energy"  # "energy" (flight-path frame, total energy; the default by tools/robustness.py), "path" or "rate" (body rates)
    leader: str = "aircraft"  # "aircraft": the root is flown too; "virtual": the root is the kinematic reference
    fdm_hz_line: int | None = None
    parent_twist: str = "commanded"  # the parents' twists the followers feed forward: "commanded" or "measured"
    # a flown root's reference rides the air's vertical motion in turbulence (fwformation.sim.airmass): "auto" (the
    # default, by tools/robustness.py and weather_report.py: "vertical" in light and moderate turbulence on the
    # coherent field, "none" in severe and in JSBSim's per-aircraft gusts, which the followers do not share),
    # "vertical" or "none"; the wind it rides low-passed with leader_air_filter_s, its
    # offset decaying back to the scenario's path with leader_air_recovery_s (None: never)
    leader_air: str = "auto"
    leader_air_recovery_s: float | None = 30.0
    leader_air_filter_s: float = 3.0
    leader_air_tilt: bool = False  # the root's law is given the reference pitched onto the velocity it rides at
    # "spare_power": the recovery pauses while the root's throttle is held at the stop it would push against
    # (not up at full throttle, not down at idle); "formation_power": while any aircraft's is (every throttle read
    # directly, no link model: an ideal); "always": it never pauses
    leader_air_recovery: str = "spare_power"


@dataclass(frozen=True)
class ShearSpec:
    """The mean wind's profile with height (:class:`fwformation.backends.atmosphere.Shear` has the formulas)."""

    model: str = "none"  # none | log (MIL-F-8785C, from the wind at 20 ft) | power
    z0_m: float = 0.6096  # log law's roughness length: 2 ft (0.15 ft for terminal flight phases)
    ref_height_m: float = 6.096  # the height wind_ned is given at: 20 ft
    exponent: float = 1.0 / 7.0  # power law


@dataclass(frozen=True)
class EnvironmentSpec:
    """Wind and turbulence of the 6-DOF backends (:mod:`fwformation.backends.atmosphere`, docs/atmosphere.md)."""

    wind_ned_mps: tuple = (0.0, 0.0, 0.0)  # the mean wind, NED m/s (at shear.ref_height_m with shear)
    turbulence: str = "none"  # none | light | moderate | severe (MIL-F-8785C / MIL-HDBK-1797 severities)
    turbulence_field: str = "coherent"  # coherent (one field for every aircraft) | jsbsim (JSBSim's own, per aircraft)
    spectrum: str = "von_karman"  # or dryden (coherent field only)
    sigma_mps: float | None = None  # overrides the severity's intensities (every component)
    scale_length_m: float | None = None  # overrides its scale lengths (the longitudinal integral scale)
    shear: ShearSpec = field(default_factory=ShearSpec)
    wind_gradient_per_s: tuple = (0.0, 0.0, 0.0, 0.0)  # d(W_n, W_e)/d(N, E) row by row, 1/s


@dataclass(frozen=True)
class Scenario:
    """A validated scenario, SI units throughout."""

    name: str
    duration_s: float
    dt_s: float
    reference: Reference
    controller: ControllerSpec
    leader_limits: Limits | None
    follower_limits: Limits | None
    agents: tuple
    dag: Dag
    seed: int = 0
    source: str = "<scenario>"
    description: str = ""
    backend: BackendSpec = field(default_factory=BackendSpec)
    environment: EnvironmentSpec = field(default_factory=EnvironmentSpec)
    raw: dict = field(default_factory=dict, repr=False, compare=False)
    links: object = None  # fwformation.config.links.LinksSpec, or None: every follower reads its parents' present states
    sensors: object = None  # fwformation.config.sensors.SensorsSpec, or None: every agent flies on its true state

    @property
    def n_steps(self) -> int:
        """Number of control steps, ``round(duration / dt)``."""
        return int(round(self.duration_s / self.dt_s))

    def limits_of(self, k: int) -> Limits | None:
        """The input bounds of agent ``k`` (its own, else leader's for the root, follower's otherwise)."""
        a = self.agents[k]
        if a.limits is not None:
            return a.limits
        return self.leader_limits if k == self.dag.root else self.follower_limits

    def with_duration(self, duration_s: float) -> "Scenario":
        """A copy with another duration (the CLI's ``--duration``)."""
        if not (duration_s > 0 and math.isfinite(duration_s)):
            raise ScenarioError(self.source, "duration", f"must be a positive number of seconds, got {duration_s!r}")
        return replace(self, duration_s=float(duration_s))

    def with_seed(self, seed: int) -> "Scenario":
        """The same scenario with another random seed (initial-error draws and whatever else is seeded)."""
        return replace(self, seed=int(seed))


# ---------------------------------------------------------------- validation
class _V:
    """Validation helpers bound to one file."""

    def __init__(self, file: str):
        self.file = file

    def fail(self, path, msg, line=None):
        raise ScenarioError(self.file, path, msg, line)

    @staticmethod
    def line_of(container, key):
        if isinstance(container, _Map):
            return container.lines.get(key, container.line)
        if isinstance(container, _Seq) and isinstance(key, int) and key < len(container.lines):
            return container.lines[key]
        return getattr(container, "line", None)

    def mapping(self, value, path, allowed, required=(), line=None):
        if not isinstance(value, dict):
            self.fail(path, f"must be a mapping, got {_kind(value)}", line)
        for k in value:
            if k not in allowed:
                self.fail(
                    _join(path, k),
                    f"unknown key (allowed: {', '.join(allowed)})",
                    self.line_of(value, k),
                )
        for k in required:
            if k not in value:
                self.fail(_join(path, k), "missing required key", getattr(value, "line", line))
        return value

    def number(self, container, key, path, *, positive=False, nonneg=False, default=None, lo=None, hi=None):
        line = self.line_of(container, key)
        if not _has(container, key):
            if default is None:
                self.fail(path, "missing required key", getattr(container, "line", None))
            return default
        v = _finite(self, container[key], path, line, "must be a number")
        if positive and v <= 0:
            self.fail(path, f"must be positive, got {v:g}", line)
        if nonneg and v < 0:
            self.fail(path, f"must not be negative, got {v:g}", line)
        if lo is not None and v < lo:
            self.fail(path, f"must be >= {lo:g}, got {v:g}", line)
        if hi is not None and v > hi:
            self.fail(path, f"must be <= {hi:g}, got {v:g}", line)
        return v

    def vector(self, container, key, path, n=3, default=None):
        line = self.line_of(container, key)
        if key not in container:
            if default is None:
                self.fail(path, "missing required key", getattr(container, "line", None))
            return tuple(default)
        v = container[key]
        if not isinstance(v, list) or len(v) != n:
            self.fail(path, f"must be a list of {n} numbers, got {_kind(v)}", line)
        return tuple(_finite(self, x, f"{path}[{i}]", self.line_of(v, i), "must be a finite number") for i, x in enumerate(v))

    def choice(self, container, key, path, options, default):
        if key not in container:
            return default
        v = container[key]
        if not isinstance(v, str) or v not in options:
            self.fail(path, f"must be one of {', '.join(options)}, got {_kind(v)}", self.line_of(container, key))
        return v

    def expr(self, container, key, path):
        try:
            return compile_expression(container[key])
        except ExpressionError as exc:
            self.fail(path, str(exc), self.line_of(container, key))


def _finite(v: "_V", x, path, line, what) -> float:
    """``x`` as a float: a number (not a boolean), finite, at most MAX_MAGNITUDE in size."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        v.fail(path, f"{what}, got {_kind(x)}", line)
    if isinstance(x, int) and abs(x) > MAX_MAGNITUDE:
        v.fail(path, f"must be at most {MAX_MAGNITUDE:g} in size, got an integer of {len(str(abs(x)))} digits", line)
    x = float(x)
    if not math.isfinite(x):
        v.fail(path, f"must be finite, got {x}", line)
    if abs(x) > MAX_MAGNITUDE:
        v.fail(path, f"must be at most {MAX_MAGNITUDE:g} in size, got {x:g}", line)
    return x


def _has(container, key):
    if isinstance(container, list):
        return isinstance(key, int) and 0 <= key < len(container)
    return key in container


def _join(path, key):
    key = clip(key, 60)
    return f"{path}.{key}" if path else key


def _kind(v):
    if v is None:
        return "nothing (null)"
    if isinstance(v, bool):
        return f"a boolean ({v})"
    if isinstance(v, int) and abs(v) > 10**20:
        return f"an integer of {len(str(abs(v)))} digits"
    if isinstance(v, (int, float)):
        return f"the number {v!r}"
    if isinstance(v, str):
        return f"the string {clip(repr(v), 60)}"
    if isinstance(v, list):
        return f"a list of {len(v)}"
    if isinstance(v, dict):
        return "a mapping"
    return type(v).__name__


def _limits(v: _V, node, path, line=None) -> Limits:
    v.mapping(node, path, ("alpha", "v"), ("alpha", "v"), line)
    alpha = v.number(node, "alpha", f"{path}.alpha", positive=True)
    lo, hi = v.vector(node, "v", f"{path}.v", n=2)
    if not (0 < lo < hi):
        v.fail(f"{path}.v", f"must be [lo, hi] with 0 < lo < hi, got [{lo:g}, {hi:g}]", v.line_of(node, "v"))
    return Limits(alpha, lo, hi)


def _omega_list(v: _V, node, key, path):
    line = v.line_of(node, key)
    om = node[key]
    if not isinstance(om, list) or len(om) != 3:
        v.fail(path, f"must be a list of 3 numbers or expressions in t, got {_kind(om)}", line)
    return tuple(v.expr(om, i, f"{path}[{i}]") for i in range(3))


def _reference(v: _V, node, path, duration) -> Reference:
    v.mapping(node, path, ("v", "omega", "segments", "initial"), ("v", "initial"))
    if ("omega" in node) == ("segments" in node):
        v.fail(path, "give exactly one of 'omega' (one twist) or 'segments' (a schedule)", node.line)
    speed = v.expr(node, "v", f"{path}.v")
    segs = []
    if "omega" in node:
        segs.append(Segment(None, _omega_list(v, node, "omega", f"{path}.omega"), speed))
    else:
        seq = node["segments"]
        if not isinstance(seq, list) or not seq:
            v.fail(f"{path}.segments", "must be a non-empty list of segments", v.line_of(node, "segments"))
        prev = -math.inf
        for i, s in enumerate(seq):
            sp = f"{path}.segments[{i}]"
            v.mapping(s, sp, ("until", "omega", "v"), ("omega",), v.line_of(seq, i))
            last = i == len(seq) - 1
            if "until" in s:
                until = v.number(s, "until", f"{sp}.until")
                if until <= prev:
                    v.fail(f"{sp}.until", f"must increase from segment to segment ({until:g} <= {prev:g})", v.line_of(s, "until"))
                prev = until
            elif not last:
                v.fail(f"{sp}.until", "missing: only the last segment may omit 'until'", s.line)
            else:
                until = None
            seg_v = v.expr(s, "v", f"{sp}.v") if "v" in s else speed
            segs.append(Segment(until, _omega_list(v, s, "omega", f"{sp}.omega"), seg_v))
        if segs[-1].until_s is not None and segs[-1].until_s < duration:
            v.fail(
                f"{path}.segments[{len(seq) - 1}].until",
                f"the schedule ends at t = {segs[-1].until_s:g} s before the duration {duration:g} s; "
                "omit 'until' on the last segment",
                v.line_of(seq[-1], "until"),
            )
    init = v.mapping(node["initial"], f"{path}.initial", ("position", "euler_deg"), ("position",), v.line_of(node, "initial"))
    pos = v.vector(init, "position", f"{path}.initial.position")
    eul = np.radians(v.vector(init, "euler_deg", f"{path}.initial.euler_deg", default=(0, 0, 0)))
    ref = Reference(segs, se3_from_rp(euler_to_R(*eul), pos))
    # every entry must be finite over the run, and v positive (a fixed wing cannot hover)
    ts = np.linspace(0.0, duration, 2001)
    xs = ref.twist(ts)
    bad = ~np.isfinite(xs)
    if bad.any():
        k, c = np.argwhere(bad)[0]
        v.fail(path, f"the {['omega[0]', 'omega[1]', 'omega[2]', 'v'][min(c, 3)]} expression is not finite at t = {ts[k]:g} s", node.line)
    if np.any(xs[:, 3] <= 0):
        k = int(np.argmax(xs[:, 3] <= 0))
        v.fail(f"{path}.v", f"the reference speed must stay positive, it is {xs[k, 3]:g} m/s at t = {ts[k]:g} s", v.line_of(node, "v"))
    return ref


def _agent(v: _V, node, path, line) -> tuple[AgentSpec, list]:
    allowed = ("id", "parents", "weights", "offset", "phi_deg", "attitude", "initial_error", "limits", "aircraft")
    v.mapping(node, path, allowed, ("id",), line)
    aid = node["id"]
    if isinstance(aid, bool) or not isinstance(aid, (str, int)):
        v.fail(f"{path}.id", f"must be an agent id (letters, digits, '_', '-', '.'), got {_kind(aid)}", v.line_of(node, "id"))
    aid = str(aid)
    problem = check_id(aid, "an agent id")
    if problem:
        v.fail(f"{path}.id", problem, v.line_of(node, "id"))
    parents = node.get("parents", [])
    if not isinstance(parents, list):
        v.fail(f"{path}.parents", f"must be a list of agent ids, got {_kind(parents)}", v.line_of(node, "parents"))
    for j, p in enumerate(parents):
        if isinstance(p, bool) or not isinstance(p, (str, int)):
            v.fail(f"{path}.parents[{j}]", f"must be an agent id, got {_kind(p)}", v.line_of(parents, j))
    parents = [str(p) for p in parents]
    m = len(parents)
    if m == 0:
        for k in ("weights", "offset", "phi_deg", "attitude"):
            if k in node:
                v.fail(f"{path}.{k}", "the root (no parents) tracks the reference itself and takes no slot", v.line_of(node, k))
        offset, phi, att, weights = (0.0, 0.0, 0.0), 0.0, "identity", ()
    else:
        offset = v.vector(node, "offset", f"{path}.offset")
        phi = math.radians(v.number(node, "phi_deg", f"{path}.phi_deg", default=0.0, lo=-180.0, hi=180.0))
        att = v.choice(node, "attitude", f"{path}.attitude", ("theorem1", "identity"), "theorem1")
        if "weights" in node:
            w = node["weights"]
            wl = v.line_of(node, "weights")
            if not isinstance(w, list) or len(w) != m - 1:
                v.fail(f"{path}.weights", f"must be a list of {m - 1} numbers for {m} parents (lambda_1..lambda_{m - 1} of Definition 2), got {_kind(w)}", wl)
            weights = tuple(v.number(w, i, f"{path}.weights[{i}]", lo=0.0, hi=1.0) for i in range(m - 1))
        else:  # equal weights: lambda_k = 1/(k+1) averages the k+1 parents seen so far
            weights = tuple(1.0 / (k + 2) for k in range(m - 1))
    pe, ae = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    ps, as_ = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    if "initial_error" in node:
        ie = v.mapping(node["initial_error"], f"{path}.initial_error", INITIAL_ERROR_KEYS, (), v.line_of(node, "initial_error"))
        pe = v.vector(ie, "position", f"{path}.initial_error.position", default=(0, 0, 0))
        ae = tuple(math.radians(x) for x in v.vector(ie, "euler_deg", f"{path}.initial_error.euler_deg", default=(0, 0, 0)))
        ps = _sigma(v, ie, "position_sigma_m", f"{path}.initial_error.position_sigma_m")
        as_ = tuple(math.radians(x) for x in _sigma(v, ie, "attitude_sigma_deg", f"{path}.initial_error.attitude_sigma_deg"))
    lim = _limits(v, node["limits"], f"{path}.limits", v.line_of(node, "limits")) if "limits" in node else None
    aircraft = None
    if "aircraft" in node:
        aircraft = _airframe_name(v, node, f"{path}.aircraft")
    spec = AgentSpec(aid, tuple(parents), weights, offset, phi, att, pe, ae, lim, ps, as_)
    return replace(spec, aircraft=aircraft), parents


INITIAL_ERROR_KEYS = ("position", "euler_deg", "position_sigma_m", "attitude_sigma_deg")


def _sigma(v: _V, node, key, path) -> tuple:
    """A standard deviation per axis: one non-negative number for all three, or a list of three."""
    if key not in node:
        return (0.0, 0.0, 0.0)
    val = node[key]
    if isinstance(val, list):
        if len(val) != 3:
            v.fail(path, f"must be a non-negative number or a list of 3, got {_kind(val)}", v.line_of(node, key))
        return tuple(v.number(val, i, f"{path}[{i}]", nonneg=True) for i in range(3))
    if isinstance(val, bool) or not isinstance(val, (int, float)):
        v.fail(path, f"must be a non-negative number or a list of 3, got {_kind(val)}", v.line_of(node, key))
    s = v.number(node, key, path, nonneg=True)
    return (s, s, s)


TOP_KEYS = ("name", "description", "duration", "dt", "seed", "reference", "controller", "limits", "agents", "backend", "environment",
            "links", "sensors")
TURBULENCE = ("none", "light", "moderate", "severe")


#: the fastest FDM a scenario may ask for, as ``fwformation vehicle --fdm-hz`` (faster ones would step for ever)
MAX_FDM_HZ = 10000.0


def default_fdm_hz(dt_s: float) -> float:
    """The JSBSim rate when a scenario gives none: 120 Hz where ``120 dt`` is whole, else the
    lowest whole multiple of the control rate ``1/dt`` that is at least 100 Hz (``dt: 0.01`` ->
    100 Hz, ``dt: 0.007`` -> 142.9 Hz), so that every ``dt`` has a rate the controller divides."""
    k = 120.0 * dt_s
    if abs(k - round(k)) <= 1e-9 * max(1.0, k) and round(k) >= 1:
        return 120.0
    return max(1, math.ceil(100.0 * dt_s - 1e-9)) / dt_s


def _backend_spec(v: _V, node, line, dt_s: float) -> "BackendSpec":
    d = BackendSpec()
    v.mapping(node, "backend", ("fdm_hz", "aircraft", "inner_loop", "leader", "parent_twist", "leader_air",
                                "leader_air_recovery_s", "leader_air_filter_s", "leader_air_tilt",
                                "leader_air_recovery"), (), line)
    fdm_hz = v.number(node, "fdm_hz", "backend.fdm_hz", positive=True, hi=MAX_FDM_HZ, default=default_fdm_hz(dt_s))
    aircraft = _airframe_name(v, node, "backend.aircraft") if "aircraft" in node else d.aircraft
    inner = v.choice(node, "inner_loop", "backend.inner_loop", ("path", "energy", "rate"), d.inner_loop)
    leader = v.choice(node, "leader", "backend.leader", ("aircraft", "virtual"), d.leader)
    parent_twist = v.choice(node, "parent_twist", "backend.parent_twist", ("commanded", "measured"), d.parent_twist)
    air = v.choice(node, "leader_air", "backend.leader_air", ("auto", "vertical", "none"), d.leader_air)
    rec = d.leader_air_recovery_s
    if _has(node, "leader_air_recovery_s") and node["leader_air_recovery_s"] is None:
        rec = None  # null: the offset never decays
    elif _has(node, "leader_air_recovery_s"):
        rec = v.number(node, "leader_air_recovery_s", "backend.leader_air_recovery_s", positive=True, hi=1e6)
    filt = v.number(node, "leader_air_filter_s", "backend.leader_air_filter_s", nonneg=True, hi=1e6,
                    default=d.leader_air_filter_s)
    tilt = d.leader_air_tilt
    if _has(node, "leader_air_tilt"):
        tilt = node["leader_air_tilt"]
        if not isinstance(tilt, bool):
            v.fail("backend.leader_air_tilt", f"must be true or false, got {_kind(tilt)}", v.line_of(node, "leader_air_tilt"))
    recovery = v.choice(node, "leader_air_recovery", "backend.leader_air_recovery", ("spare_power", "formation_power", "always"),
                        d.leader_air_recovery)
    if _has(node, "leader_air") and air == "vertical" and leader == "virtual":
        v.fail("backend.leader_air", f"{air!r} moves a flown leader's reference with the air it flies in; "
               "backend.leader is 'virtual' (no aircraft, no air)", v.line_of(node, "leader_air"))
    return BackendSpec(fdm_hz, aircraft.strip(), inner, leader, getattr(node, "lines", {}).get("fdm_hz"), parent_twist,
                       air, rec, filt, tilt, recovery)


def _airframe_name(v: _V, node, path) -> str:
    """An airframe: a name (an id: letters, digits, '_', '-', '.'; never a path into or out of aircraft/),
    or explicitly the path of an airframe file ending in .yaml (``fwformation tune``'s output)."""
    name = node["aircraft"]
    line = v.line_of(node, "aircraft")
    if not isinstance(name, str):
        v.fail(path, f"must be an airframe name, got {_kind(name)}", line)
    name = name.strip()
    if name.endswith((".yaml", ".yml")):
        if len(name) > 4096 or not name.isprintable():
            v.fail(path, f"must be a printable path of at most 4096 characters, got {_kind(name)}", line)
        return name
    problem = check_id(name, "an airframe name")
    if problem:
        v.fail(path, f"{problem} (or the path of an airframe file ending in .yaml)", line)
    return name


ENVIRONMENT_KEYS = ("wind_ned", "shear", "wind_gradient_per_s", "turbulence", "turbulence_field", "spectrum",
                    "sigma_mps", "scale_length_m")
SHEAR_KEYS = ("model", "z0_m", "ref_height_m", "exponent")


def _shear_spec(v: _V, node, key, path) -> "ShearSpec":
    d = ShearSpec()
    if key not in node:
        return d
    val = node[key]
    line = v.line_of(node, key)
    models = ("none", "log", "power")
    if isinstance(val, str):
        if val not in models:
            v.fail(path, f"must be one of {', '.join(models)} or a mapping with 'model', got {val!r}", line)
        return ShearSpec(model=val)
    v.mapping(val, path, SHEAR_KEYS, ("model",), line)
    model = v.choice(val, "model", f"{path}.model", models, "none")
    z0 = v.number(val, "z0_m", f"{path}.z0_m", positive=True, default=d.z0_m)
    href = v.number(val, "ref_height_m", f"{path}.ref_height_m", positive=True, default=d.ref_height_m)
    exp = v.number(val, "exponent", f"{path}.exponent", lo=0.0, hi=1.0, default=d.exponent)
    if model == "log" and not z0 < href:
        v.fail(f"{path}.z0_m", f"must be below ref_height_m ({z0:g} >= {href:g} m)", v.line_of(val, "z0_m"))
    if model != "log" and "z0_m" in val:
        v.fail(f"{path}.z0_m", "is the log law's roughness length: only with model: log", v.line_of(val, "z0_m"))
    if model != "power" and "exponent" in val:
        v.fail(f"{path}.exponent", "is the power law's: only with model: power", v.line_of(val, "exponent"))
    return ShearSpec(model, z0, href, exp)


def _environment_spec(v: _V, node, line) -> "EnvironmentSpec":
    d = EnvironmentSpec()
    v.mapping(node, "environment", ENVIRONMENT_KEYS, (), line)
    wind = v.vector(node, "wind_ned", "environment.wind_ned", default=(0.0, 0.0, 0.0))
    turb = v.choice(node, "turbulence", "environment.turbulence", TURBULENCE, "none")
    tf = v.choice(node, "turbulence_field", "environment.turbulence_field", ("coherent", "jsbsim"), d.turbulence_field)
    spectrum = v.choice(node, "spectrum", "environment.spectrum", ("von_karman", "dryden"), d.spectrum)
    sigma = v.number(node, "sigma_mps", "environment.sigma_mps", positive=True, hi=30.0) if "sigma_mps" in node else None
    scale = (v.number(node, "scale_length_m", "environment.scale_length_m", lo=5.0, hi=20000.0)
             if "scale_length_m" in node else None)
    for key in ("sigma_mps", "scale_length_m", "spectrum"):
        if key not in node:
            continue
        if turb == "none":
            v.fail(f"environment.{key}", "turbulence is none: set environment.turbulence to a severity (light, "
                   f"moderate, severe) to turn the field on; {key} then overrides its value", v.line_of(node, key))
        if tf == "jsbsim":
            v.fail(f"environment.{key}", "only for turbulence_field: coherent (JSBSim's own model is MIL-F-8785C "
                   "Dryden with its own intensities and scales)", v.line_of(node, key))
    shear = _shear_spec(v, node, "shear", "environment.shear")
    grad = (0.0, 0.0, 0.0, 0.0)
    if "wind_gradient_per_s" in node:
        g = node["wind_gradient_per_s"]
        gl = v.line_of(node, "wind_gradient_per_s")
        if not isinstance(g, list) or len(g) != 2 or not all(isinstance(r, list) and len(r) == 2 for r in g):
            v.fail("environment.wind_gradient_per_s", "must be [[dWn/dN, dWn/dE], [dWe/dN, dWe/dE]] in 1/s, "
                   f"got {_kind(g)}", gl)
        grad = tuple(v.number(g[r], c, f"environment.wind_gradient_per_s[{r}][{c}]", lo=-0.1, hi=0.1)
                     for r in range(2) for c in range(2))
    return EnvironmentSpec(wind, turb, tf, spectrum, sigma, scale, shear, grad)


def steps_problem(duration_s: float, dt_s: float):
    """None if ``duration_s`` is a whole number (at most MAX_STEPS) of steps ``dt_s``, else ``(key, message)``."""
    if dt_s > duration_s:
        return "dt", f"must not exceed the duration ({dt_s:g} > {duration_s:g} s)"
    steps = duration_s / dt_s
    if steps > MAX_STEPS:
        return "duration", f"duration/dt = {steps:.3g} steps, more than the {MAX_STEPS:.0e} a run may have"
    # a whole number to within a millionth of a step (the quotient's rounding is ~1e-16 relative: < 1e-7 steps here)
    if abs(steps - round(steps)) > 1e-6:
        return "duration", f"must be a whole number of steps dt = {dt_s:g} s (duration/dt = {steps:.10g})"
    return None


def parse_scenario(data, file: str = "<scenario>") -> Scenario:
    """Validate a scenario already read from YAML (a mapping) and build it."""
    v = _V(file)
    v.mapping(data, "", TOP_KEYS, ("duration", "dt", "reference", "agents"), getattr(data, "line", None))
    name = data.get("name", Path(file).stem)
    if not isinstance(name, str) or not name.strip():
        v.fail("name", f"must be a non-empty string, got {_kind(name)}", v.line_of(data, "name"))
    if len(name) > NAME_MAX_LEN or not name.isprintable():
        v.fail("name", f"must be one line of at most {NAME_MAX_LEN} printable characters, got {_kind(name)}", v.line_of(data, "name"))
    description = data.get("description", "")
    if not isinstance(description, str) or len(description) > 10_000:
        v.fail("description", f"must be a string of at most 10000 characters, got {_kind(description)}", v.line_of(data, "description"))
    duration = v.number(data, "duration", "duration", positive=True)
    dt = v.number(data, "dt", "dt", positive=True)
    problem = steps_problem(duration, dt)
    if problem:
        key, msg = problem
        v.fail(key, msg, v.line_of(data, key))
    if "seed" in data:
        seed = data["seed"]
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
            v.fail("seed", f"must be an integer from 0 to 2**63 - 1, got {_kind(seed)}", v.line_of(data, "seed"))
    else:
        seed = 0
    ref = _reference(v, data["reference"], "reference", duration)
    ctrl = ControllerSpec()
    if "controller" in data:
        c = v.mapping(data["controller"], "controller", ("kp", "ka", "virtual_parent_twist", "prti_feedforward", "attitude_form"), (), v.line_of(data, "controller"))
        ctrl = ControllerSpec(
            kp=v.number(c, "kp", "controller.kp", positive=True, default=ctrl.kp),
            ka=v.number(c, "ka", "controller.ka", positive=True, default=ctrl.ka),
            virtual_parent_twist=v.choice(c, "virtual_parent_twist", "controller.virtual_parent_twist", ("exact", "linear"), ctrl.virtual_parent_twist),
            prti_feedforward=v.choice(c, "prti_feedforward", "controller.prti_feedforward", ("exact", "ideal", "finite_difference", "none"), ctrl.prti_feedforward),
            attitude_form=v.choice(c, "attitude_form", "controller.attitude_form", ("atan2", "paper"), ctrl.attitude_form),
        )
    lead = foll = None
    if "limits" in data:
        lm = v.mapping(data["limits"], "limits", ("leader", "follower"), (), v.line_of(data, "limits"))
        if "leader" in lm:
            lead = _limits(v, lm["leader"], "limits.leader", v.line_of(lm, "leader"))
        if "follower" in lm:
            foll = _limits(v, lm["follower"], "limits.follower", v.line_of(lm, "follower"))
    agents_node = data["agents"]
    if not isinstance(agents_node, list) or not agents_node:
        v.fail("agents", f"must be a non-empty list of agents, got {_kind(agents_node)}", v.line_of(data, "agents"))
    specs, parents = [], []
    for i, a in enumerate(agents_node):
        spec, par = _agent(v, a, f"agents[{i}]", v.line_of(agents_node, i))
        specs.append(spec)
        parents.append(par)
    try:
        dag = build_dag([s.id for s in specs], parents, "agents")
    except TopologyError as exc:
        line = None
        idx = exc.path[len("agents["):].split("]")[0] if exc.path.startswith("agents[") else ""
        if idx.isdigit() and int(idx) < len(agents_node):
            node = agents_node[int(idx)]
            line = v.line_of(node, "parents") if isinstance(node, dict) else None
        raise ScenarioError(file, exc.path, exc.message, line) from None
    links = sensors = None
    if "links" in data:  # the DAG's edges as radio links (fwformation/links.py)
        from .links import parse_links

        links = parse_links(v, data["links"], dag, dt, v.line_of(data, "links"))
    if "sensors" in data:  # own-state estimation (fwformation/sensors.py)
        from .sensors import parse_sensors

        sensors = parse_sensors(v, data["sensors"], dt, v.line_of(data, "sensors"))
    return Scenario(
        name=name.strip(),
        duration_s=duration,
        dt_s=dt,
        reference=ref,
        controller=ctrl,
        leader_limits=lead,
        follower_limits=foll,
        agents=tuple(specs),
        dag=dag,
        seed=seed,
        source=file,
        description=description,
        backend=(_backend_spec(v, data["backend"], v.line_of(data, "backend"), dt) if "backend" in data
                 else BackendSpec(fdm_hz=default_fdm_hz(dt))),
        environment=_environment_spec(v, data["environment"], v.line_of(data, "environment")) if "environment" in data else EnvironmentSpec(),
        raw=data,
        links=links,
        sensors=sensors,
    )


def load_scenario(path, max_bytes: int = MAX_SCENARIO_BYTES) -> Scenario:
    """Read and validate a scenario file.

    Parameters
    ----------
    path : path
    max_bytes : int
        The largest file read (:data:`MAX_SCENARIO_BYTES` by default).

    Raises
    ------
    ScenarioError
        A missing, unreadable, oversized or non-regular file (a FIFO or a
        device is refused before it is read), YAML syntax or beyond the
        loader's bounds (:mod:`fwformation.config.yamlread`), or any invalid content.
    """
    file = str(path)
    try:
        text = read_text(path, max_bytes, "scenario file", "--max-scenario-mb")
    except InputFileError as exc:
        raise ScenarioError(file, "", str(exc)) from None
    data = load_yaml_text(text, file)
    if data is None:
        raise ScenarioError(file, "", "the file is empty")
    if not isinstance(data, dict):
        raise ScenarioError(file, "", f"the top level must be a mapping, got {_kind(data)}")
    return parse_scenario(data, file)


def load_yaml_text(text: str, file: str = "<scenario>"):
    """YAML text through the bounded loader; every problem a :class:`ScenarioError` (``FILE: YAML: ...``)."""
    try:
        return yaml.load(text, Loader=_Loader)  # noqa: S506 - _Loader is a SafeLoader
    except YamlLimitError as exc:
        raise ScenarioError(file, "", exc.message, exc.line) from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark else None
        raise ScenarioError(file, "", f"YAML: {exc.problem or exc.context}", line) from None
    except yaml.YAMLError as exc:
        raise ScenarioError(file, "", f"YAML: {clip(str(exc).splitlines()[0] if str(exc) else type(exc).__name__, 200)}") from None
    except RecursionError:
        raise ScenarioError(file, "", "YAML: nested too deeply") from None


# ------------------------------------------------------------ bundled files
def bundled_dir(kind: str) -> Path:
    """The directory of the bundled ``scenarios`` or ``aircraft``.

    Installed from a wheel they sit in ``fwformation/_data/<kind>``; in a source
    checkout (or an editable install) they are the repository's top-level folders.
    """
    here = Path(__file__).resolve().parents[1]  # the fwformation package
    installed = here / "_data" / kind
    if installed.is_dir():
        return installed
    return here.parent / kind


def resolve_scenario_path(name_or_path: str) -> Path:
    """A path as given if it exists, else the bundled scenario of that name (``paper_5_helix``)."""
    p = Path(name_or_path)
    if p.exists():
        return p
    if p.suffix in ("", ".yaml", ".yml") and len(p.parts) == 1:
        stem = p.stem if p.suffix else p.name
        for ext in (".yaml", ".yml"):
            cand = bundled_dir("scenarios") / f"{stem}{ext}"
            if cand.is_file():
                return cand
    return p
