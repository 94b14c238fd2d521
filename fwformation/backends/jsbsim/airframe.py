"""Airframes for the JSBSim backend: where a model lives, its inner-loop data, load and trim.

An airframe is a name with a YAML file of inner-loop data beside its XML:

* our models: ``aircraft/<name>/<name>.xml`` with ``aircraft/<name>/<name>.yaml``
  (``aerosonde``; see ``aircraft/README.md``);
* stock JSBSim airframes (``c172p``, ``J3Cub``): the XML ships inside the
  ``jsbsim`` package, our data for them is ``aircraft/stock/<name>.yaml``
  (``stock: true``).

The YAML carries the surface property names and scales, the limits (bank,
load factor, alpha, airspeed envelope, climb rate) and the autopilot gains
(``autopilot:``); none of them live in code.

JSBSim is imported here and only here (and in the backend), so the kinematic
side of the package never pays for it. ``JSBSIM_DEBUG=0`` is set before the
import and JSBSim's console logger is replaced by one that keeps only fatal
messages (a failed trim prints even at debug level 0; it also raises, so
nothing is lost).
"""

from __future__ import annotations

import copy

import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from fwformation.config.airframe import STANDARD_PROPERTIES, parse_airframe_text
from fwformation.config.scenario import bundled_dir
from fwformation.config.yamlread import read_text
from fwformation.constants import FT_M, LBF_N
from fwformation.errors import AirframeError, InputFileError

__all__ = ["FT", "Airframe", "AirframeError", "find_airframe", "available_airframes", "load_fdm", "prespin_propeller", "trim_level",
           "stock_models", "bare_stock_airframe"]

log = logging.getLogger(__name__)

FT = FT_M  # m per ft (fwformation.constants)
LBF = LBF_N  # N per lbf

_INTEGRATORS = (
    "simulation/integrator/rate/rotational",
    "simulation/integrator/rate/translational",
    "simulation/integrator/position/rotational",
    "simulation/integrator/position/translational",
)


def _jsbsim():
    os.environ.setdefault("JSBSIM_DEBUG", "0")
    import jsbsim

    if hasattr(jsbsim, "set_logger") and hasattr(jsbsim, "DefaultLogger"):
        jsbsim.set_logger(jsbsim.DefaultLogger(jsbsim.LogLevel.FATAL))
    return jsbsim


@dataclass(frozen=True)
class Airframe:
    """An airframe and its data (SI units)."""

    name: str
    model: str  # the JSBSim fdm_config name
    aircraft_dir: Path
    engine_dir: Path
    systems_dir: Path
    data: dict = field(repr=False)

    @property
    def limits(self) -> dict:
        """The ``limits:`` section (every key of the schema present)."""
        return self.data["limits"]

    @property
    def envelope_mps(self) -> tuple:
        """``(v_min, v_max)`` of the airspeed envelope, m/s."""
        lo, hi = self.limits["airspeed_envelope_mps"]
        return float(lo), float(hi)

    @property
    def gains(self) -> dict:
        """The ``autopilot:`` gains (every key of the schema present)."""
        return self.data["autopilot"]

    def surface(self, name: str) -> dict:
        """The YAML data of one control surface (property name, scale, limits)."""
        return self.data["surfaces"][name]


def available_airframes() -> list:
    """Names that :func:`find_airframe` knows."""
    root = bundled_dir("aircraft")
    names = [p.name for p in sorted(root.iterdir()) if (p / f"{p.name}.yaml").is_file()] if root.is_dir() else []
    stock = root / "stock"
    if stock.is_dir():
        names += [p.stem for p in sorted(stock.glob("*.yaml"))]
    return names


_YAML_CACHE: dict = {}
MAX_AIRFRAME_BYTES = 1_000_000  # an airframe's data is a few kB (its trim tables included)


def _read_yaml(path: Path):
    """An airframe's YAML, parsed once per process and file version (a 10-aircraft run asks 10 times;
    a sweep's worker thousands): keyed by path, size and modification time."""
    try:
        st = path.stat()
        key = (str(path), st.st_size, st.st_mtime_ns)
        if key not in _YAML_CACHE:
            _YAML_CACHE[key] = parse_airframe_text(read_text(path, MAX_AIRFRAME_BYTES, "airframe file"), str(path))
        return _YAML_CACHE[key]
    except (OSError, InputFileError) as exc:  # not a regular file (a FIFO would block), too large, not UTF-8
        raise AirframeError(f"{path}: cannot read the airframe data: {exc}") from None


def stock_models() -> list:
    """The aircraft models that ship inside the ``jsbsim`` package (directories with ``<name>.xml``)."""
    d = Path(_jsbsim().get_default_root_dir()) / "aircraft"
    return sorted(p.name for p in d.iterdir() if (p / f"{p.name}.xml").is_file()) if d.is_dir() else []


#: the data a stock model is flown with before it is tuned (``fwformation tune``): JSBSim's usual FCS names
BARE_STOCK_DATA = {
    "stock": True, "engine_start": True, "engine_start_after_ic": False, "prespin_propeller": False,
    "surfaces": {n: dict(STANDARD_PROPERTIES[n]) for n in ("elevator", "aileron", "rudder")},
    "throttle": {**STANDARD_PROPERTIES["throttle"], "range": [0.0, 1.0]},
    "limits": {}, "autopilot": {},
}


def bare_stock_airframe(model: str) -> Airframe:
    """A stock JSBSim model with no inner-loop data yet (what ``fwformation tune`` starts from).

    Raises
    ------
    AirframeError
        No such model in the ``jsbsim`` package's ``aircraft/`` directory.
    """
    jsbsim = _jsbsim()
    aircraft_dir = Path(jsbsim.get_default_root_dir()) / "aircraft"
    model_dir = aircraft_dir / model
    if not (model_dir / f"{model}.xml").is_file():
        near = [m for m in stock_models() if m.lower() == model.lower()]
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        raise AirframeError(f"no JSBSim model {model!r} in {aircraft_dir}{hint}")
    engines = model_dir / "Engines"
    if not engines.is_dir():
        engines = aircraft_dir.parent / "engine" if (aircraft_dir.parent / "engine").is_dir() else model_dir
    data = copy.deepcopy(BARE_STOCK_DATA)
    data["model"] = model
    return Airframe(model, model, aircraft_dir, engines, model_dir, data)


def find_airframe(name: str) -> Airframe:
    """Locate an airframe by name (or by the path of its YAML file) and read its YAML data.

    ``name`` is one of :func:`available_airframes` (``aircraft/<name>/<name>.yaml`` or
    ``aircraft/stock/<name>.yaml``), or a path ending in ``.yaml`` to a file written by
    ``fwformation tune`` (a stock JSBSim model's data kept elsewhere).

    Raises
    ------
    AirframeError
        Unknown name, or a YAML file that is missing its required sections.
    """
    from fwformation.config.userdata import check_id

    root = bundled_dir("aircraft")
    if name.endswith((".yaml", ".yml")):  # an explicit file (fwformation tune's output): regular, bounded
        path = Path(name)
        if not path.is_file():
            raise AirframeError(f"{name}: no such airframe file (or not a regular file)")
        if path.stat().st_size > 10_000_000:
            raise AirframeError(f"{name}: an airframe file of {path.stat().st_size} bytes (at most 10 MB)")
        data = copy.deepcopy(_read_yaml(path))
        if not isinstance(data, dict) or not data.get("stock") or "model" not in data:
            raise AirframeError(f"{name}: an airframe file must be a stock model's data (stock: true, model: NAME)")
        if check_id(str(data["model"])):
            raise AirframeError(f"{name}: model: must be a JSBSim model name, got {str(data['model'])[:60]!r}")
        base = bare_stock_airframe(str(data["model"]))
        for key in ("surfaces", "throttle", "limits", "autopilot"):
            if key not in data:
                raise AirframeError(f"{path}: missing section {key!r}")
        return Airframe(path.stem, base.model, base.aircraft_dir, base.engine_dir, base.systems_dir, data)
    problem = check_id(str(name), "an airframe name")
    if problem:  # a name is never a path: an absolute or dotted name cannot reach outside aircraft/
        raise AirframeError(f"{problem} (or the path of an airframe file ending in .yaml)")
    own = root / name / f"{name}.yaml"
    stock = root / "stock" / f"{name}.yaml"
    if own.is_file():
        path = own
        aircraft_dir = root
        model_dir = root / name
    elif stock.is_file():
        path = stock
        jsbsim = _jsbsim()
        aircraft_dir = Path(jsbsim.get_default_root_dir()) / "aircraft"
        model_dir = aircraft_dir / name
    else:
        known = ", ".join(available_airframes()) or "none"
        raise AirframeError(f"unknown airframe {name!r} (known: {known})")
    data = copy.deepcopy(_read_yaml(path))  # validated against fwformation.config.airframe.SCHEMA, defaults filled
    model = data.get("model", name)
    if not isinstance(model, str) or check_id(model):
        raise AirframeError(f"{path}: model: must be a JSBSim model name, got {str(model)[:60]!r}")
    _check_model_xml(aircraft_dir / model / f"{model}.xml", name)
    engines = model_dir / "Engines"
    if not engines.is_dir():
        engines = aircraft_dir.parent / "engine" if (aircraft_dir.parent / "engine").is_dir() else model_dir
    return Airframe(name, model, aircraft_dir, engines, model_dir, data)


_XML_OK: set = set()
_MAX_XML_BYTES = 20_000_000


def envelope_report(scn, report=None, gust_warnings: bool = True):
    """``fwformation check --backend jsbsim``'s report: the scenario's feasibility check with each flown
    agent's airframe envelope added (:func:`fwformation.formation.ideal.envelope_check`; a virtual root is
    not flown and keeps the scenario's limits) and, in turbulence, the warnings of :func:`gust_margin_warnings`.

    Parameters
    ----------
    scn : Scenario
    report : CheckReport, optional
        The kinematic check of ``scn`` (:func:`fwformation.formation.ideal.check_scenario`); made when not given.
    gust_warnings : bool, optional
        Add :func:`gust_margin_warnings` (default); False leaves them to the caller, which wants their agents' ids.

    Returns
    -------
    CheckReport

    Raises
    ------
    AirframeError
        An agent names an airframe that cannot be found or read.
    """
    from fwformation.formation.ideal import check_scenario, envelope_check

    virtual = scn.backend.leader == "virtual"

    def limits_of(k):
        if virtual and k == scn.dag.root:
            return None
        return find_airframe(scn.agents[k].aircraft or scn.backend.aircraft).limits

    rep = envelope_check(scn, check_scenario(scn) if report is None else report, limits_of)
    if gust_warnings:
        gust_margin_warnings(scn, rep)
    return rep


def gust_margin_warnings(scn, report) -> list:
    """In turbulence, a warning on each agent whose least climb margin or least descent margin is below
    :data:`~fwformation.formation.envelope.GUST_POWER_MARGIN` RMS of the vertical gusts (MIL-HDBK-1797's, at the
    reference's mean altitude: :func:`fwformation.backends.atmosphere.scenario_turbulence`): a downdraft of that
    many RMS takes the whole climb margin, an updraft the whole descent margin (at idle the aircraft can then only
    gain speed). Nothing in calm air.

    Returns
    -------
    list of str
        The ids of the agents warned.
    """
    from fwformation.backends.atmosphere import scenario_turbulence
    from fwformation.formation.envelope import GUST_POWER_MARGIN

    params, h = scenario_turbulence(scn)
    if params is None or not params.sigma_w_mps > 0:
        return []
    sw = params.sigma_w_mps
    warned = []
    for a in report.agents:
        if a.problems:
            continue
        for what, m, gust in (("climb", a.climb_margin_mps, "a downdraft"), ("descent", a.descent_margin_mps, "an updraft")):
            if m is not None and m < GUST_POWER_MARGIN * sw:
                if a.id not in warned:
                    warned.append(a.id)
                a.warnings.append(f"6-DOF margin: {what} margin {m:.2f} m/s is {m / sw:.2f} sigma_w, less than "
                                  f"{GUST_POWER_MARGIN:g} times the vertical gusts' RMS ({sw:.2f} m/s, "
                                  f"{scn.environment.turbulence} turbulence at {h:.0f} m): {gust} of {m / sw:.2f} RMS "
                                  "takes it all; held-out random formations with less kept their slots worse in "
                                  "turbulence (docs/flight_control.md, rounds 7 and 8)")
    return warned


def _check_model_xml(xml: Path, name: str) -> None:
    """The airframe's JSBSim XML exists and is a well-formed ``<fdm_config>`` document (checked once per file version),
    so that a missing, empty or malformed model is an input error before a run, not a fault during it."""
    try:
        st = xml.stat()
    except OSError:
        raise AirframeError(f"{name}: the JSBSim model {xml} is missing") from None
    key = (str(xml), st.st_size, st.st_mtime_ns)
    if key in _XML_OK:
        return
    if not xml.is_file() or st.st_size > _MAX_XML_BYTES:
        raise AirframeError(f"{name}: the JSBSim model {xml} is not a regular file of at most {_MAX_XML_BYTES // 10**6} MB")
    import xml.etree.ElementTree as ET

    try:
        tag = ET.parse(xml).getroot().tag
    except (ET.ParseError, OSError, UnicodeError) as exc:
        raise AirframeError(f"{name}: the JSBSim model {xml} is not well-formed XML: {str(exc)[:120]}") from None
    if tag != "fdm_config":
        raise AirframeError(f"{name}: {xml} is not a JSBSim model (its root element is <{str(tag)[:40]}>, not <fdm_config>)")
    _XML_OK.add(key)


def load_fdm(af: Airframe, dt_s: float):
    """A new ``FGFDMExec`` with the airframe loaded, quiet, output disabled, at time step ``dt_s``."""
    jsbsim = _jsbsim()
    root = af.aircraft_dir.parent if af.data.get("stock") else af.aircraft_dir
    fdm = jsbsim.FGFDMExec(str(root))
    fdm.set_debug_level(0)
    fdm.set_aircraft_path(str(af.aircraft_dir))
    fdm.set_engine_path(str(af.engine_dir))
    if not af.data.get("stock"):  # stock airframes find their Systems/ where JSBSim looks by default
        fdm.set_systems_path(str(af.systems_dir))
    try:
        loaded = fdm.load_model(af.model)
    except Exception as exc:  # JSBSim's own exceptions (BaseError, LogExceptionError) on a broken model
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise AirframeError(f"JSBSim could not load {af.model!r} from {af.aircraft_dir}: {first[:200]}") from None
    if not loaded:
        raise AirframeError(f"JSBSim could not load {af.model!r} from {af.aircraft_dir}")
    fdm.disable_output()
    fdm.set_dt(dt_s)
    return fdm


def prespin_propeller(fdm, throttle: float = 0.5, seconds: float = 5.0) -> float:
    """Spin the propeller up to its steady speed without moving the airframe.

    JSBSim's trimmer finds the propeller's steady RPM with a 0.5 s time-marching
    loop; from 0 RPM an electric engine's constant power means unbounded torque,
    the loop overshoots and every trim fails ("udot doesn't appear to be
    trimmable"). This freezes the four EOM integrators, runs ``seconds`` at
    ``throttle`` so only the propeller spins up, and restores them. Returns the RPM.
    """
    saved = [fdm[p] for p in _INTEGRATORS]
    for p in _INTEGRATORS:
        fdm[p] = 0
    fdm["fcs/throttle-cmd-norm"] = throttle
    for _ in range(int(round(seconds / fdm.get_delta_t()))):
        fdm.run()
    for p, v in zip(_INTEGRATORS, saved):
        fdm[p] = v
    return _opt(fdm, "propulsion/engine/propeller-rpm")


def trim_level(fdm, airspeed_mps: float, altitude_m: float = 100.0, heading_deg: float = 0.0,
               lat_deg: float | None = None, lon_deg: float | None = None, prespin: bool = True,
               start_engines: bool = False, wind_ned_mps=None) -> dict:
    """JSBSim's full trim for straight-and-level flight at the given point; returns the trim point.

    ``airspeed_mps`` and ``heading_deg`` are the true airspeed and the heading. With a wind
    ``wind_ned_mps`` (NED, m/s) the aircraft is trimmed in calm air (JSBSim's trim in wind fails
    for many headings in winds of 9 m/s) and then restarted in the wind with the trimmed attitude
    and its ground velocity the trimmed air velocity plus the wind, through the initial condition
    (``run_ic`` replaces ``atmosphere/wind-*`` by the initial condition's horizontal wind, so a
    wind set there before is lost; the vertical wind is set after it): the same steady state
    relative to the air.

    Afterwards the user-facing surface commands are zero at trim: the elevator
    solution is in ``fcs/pitch-trim-cmd-norm`` (JSBSim puts it there) and the
    lateral solution is moved from ``fcs/aileron-cmd-norm`` / ``fcs/rudder-cmd-norm``
    into ``fcs/roll-trim-cmd-norm`` / ``fcs/yaw-trim-cmd-norm``; the throttle
    trim stays in ``fcs/throttle-cmd-norm``. The clock is reset to 0.
    ``start_engines`` starts every engine after the initial conditions are applied (some stock
    piston models trim only so; the airframe data's ``engine_start_after_ic``).

    Raises
    ------
    jsbsim.TrimFailureError
    """
    if lat_deg is not None:
        fdm["ic/lat-geod-deg"] = lat_deg
    if lon_deg is not None:
        fdm["ic/long-gc-deg"] = lon_deg
    fdm["ic/h-sl-ft"] = altitude_m / FT
    fdm["ic/vt-fps"] = airspeed_mps / FT
    fdm["ic/gamma-deg"] = 0.0
    fdm["ic/psi-true-deg"] = heading_deg
    fdm["ic/beta-deg"] = 0.0
    fdm["ic/phi-deg"] = 0.0
    for p in ("fcs/elevator-cmd-norm", "fcs/aileron-cmd-norm", "fcs/rudder-cmd-norm",
              "fcs/pitch-trim-cmd-norm", "fcs/roll-trim-cmd-norm", "fcs/yaw-trim-cmd-norm"):
        fdm[p] = 0.0
    fdm.run_ic()
    if start_engines:
        fdm["propulsion/set-running"] = -1
    if prespin:
        prespin_propeller(fdm, 0.5)
        fdm.run_ic()
    fdm["simulation/do_simple_trim"] = 1  # raises TrimFailureError on failure
    fdm["fcs/roll-trim-cmd-norm"] = fdm["fcs/roll-trim-cmd-norm"] + fdm["fcs/aileron-cmd-norm"]
    fdm["fcs/aileron-cmd-norm"] = 0.0
    fdm["fcs/yaw-trim-cmd-norm"] = fdm["fcs/yaw-trim-cmd-norm"] + fdm["fcs/rudder-cmd-norm"]
    fdm["fcs/rudder-cmd-norm"] = 0.0
    wind = [0.0, 0.0, 0.0] if wind_ned_mps is None else [float(x) for x in wind_ned_mps]
    if any(wind):
        _restart_in_wind(fdm, wind)
        if start_engines:
            fdm["propulsion/set-running"] = -1
    fdm.set_sim_time(0.0)
    return trim_point(fdm)


def _restart_in_wind(fdm, wind_ned_mps) -> None:
    """Restart a trimmed FDM with the same attitude and air-relative velocity in a wind (NED, m/s)."""
    phi, theta, psi = (math.radians(fdm[f"attitude/{a}-deg"]) for a in ("phi", "theta", "psi"))
    cf, sf, ct, st, cp, sp = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta), math.cos(psi), math.sin(psi)
    # the wind in body axes: R^T w with R = Rz(psi) Ry(theta) Rx(phi) body-to-NED
    wn, we, wd = (w / FT for w in wind_ned_mps)
    wb = (cp * ct * wn + sp * ct * we - st * wd,
          (cp * st * sf - sp * cf) * wn + (sp * st * sf + cp * cf) * we + ct * sf * wd,
          (cp * st * cf + sp * sf) * wn + (sp * st * cf - cp * sf) * we + ct * cf * wd)
    uvw = [fdm[f"velocities/{c}-fps"] for c in ("u", "v", "w")]
    fdm["ic/theta-deg"] = math.degrees(theta)
    fdm["ic/phi-deg"] = math.degrees(phi)
    fdm["ic/psi-true-deg"] = math.degrees(psi)
    fdm["ic/vw-mag-fps"] = math.hypot(wn, we)
    fdm["ic/vw-dir-deg"] = math.degrees(math.atan2(we, wn)) % 360.0  # the way it blows to
    for c, u, w in zip(("u", "v", "w"), uvw, wb):
        fdm[f"ic/{c}-fps"] = u + w  # ground-relative body velocity = air-relative + wind
    # the initial condition takes no vertical wind (run_ic sets atmosphere/wind-* to its own, horizontal):
    # carry it through run_ic as a steady gust, so that run_ic's model pass sees the whole wind, then move
    # it into the wind (the total wind, and so everything derived from it, is unchanged)
    fdm["atmosphere/gust-down-fps"] = wd
    fdm.run_ic()
    if wd:
        fdm["atmosphere/wind-down-fps"] = wd
        fdm["atmosphere/gust-down-fps"] = 0.0


def _opt(fdm, name: str) -> float:
    """A property's value, or NaN when this airframe does not have it."""
    node = fdm.get_property_manager().get_node(name, False)
    return node.get_double_value() if node is not None else math.nan


def trim_point(fdm) -> dict:
    """The state and controls of a trimmed FDM, SI units (NaN where a property is missing)."""
    return {
        "airspeed_mps": fdm["velocities/vt-fps"] * FT,
        "altitude_m": fdm["position/h-sl-ft"] * FT,
        "alpha_deg": fdm["aero/alpha-deg"],
        "theta_deg": fdm["attitude/theta-deg"],
        "phi_deg": fdm["attitude/phi-deg"],
        "beta_deg": fdm["aero/beta-deg"],
        "elevator_rad": _opt(fdm, "fcs/elevator-pos-rad"),
        "aileron_rad": _opt(fdm, "fcs/aileron-pos-rad"),
        "rudder_rad": _opt(fdm, "fcs/rudder-pos-rad"),
        "pitch_trim_norm": fdm["fcs/pitch-trim-cmd-norm"],
        "roll_trim_norm": fdm["fcs/roll-trim-cmd-norm"],
        "yaw_trim_norm": fdm["fcs/yaw-trim-cmd-norm"],
        "throttle": fdm["fcs/throttle-cmd-norm"],
        "prop_rpm": _opt(fdm, "propulsion/engine/propeller-rpm"),
        "thrust_N": _opt(fdm, "propulsion/engine/thrust-lbs") * LBF,
    }
