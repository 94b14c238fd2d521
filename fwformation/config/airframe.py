"""The airframe YAML schema: every key, its type, range and default, declared once.

An airframe's inner-loop data (``aircraft/<name>/<name>.yaml``, ``aircraft/stock/<name>.yaml``) is
validated like a scenario: an unknown key, a missing required key or a value of the wrong type or out
of range raises :class:`~fwformation.errors.AirframeError` as one line
``FILE: path.to.key: what is wrong (line N)``. :func:`validate_airframe` returns the data with every
default filled in, so the code that reads it never carries a default of its own.

SI units; angles in rad (``*_rad``), speeds in m/s (``*_mps``), as the key names say.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import yaml

from fwformation.errors import AirframeError

__all__ = ["Key", "SCHEMA", "validate_airframe", "parse_airframe_text"]

REQUIRED = object()  # a key without a default


@dataclass(frozen=True)
class Key:
    """One key of the schema: ``kind`` (``number``, ``pair``, ``str``, ``bool``, ``numbers``, ``table``), ``default``
    (``REQUIRED`` for none; ``None`` for an optional key that may be absent), and a closed range."""

    kind: str
    default: Any = REQUIRED
    lo: float = -math.inf
    hi: float = math.inf
    doc: str = ""


def _gain(default, doc=""):
    return Key("number", default, 0.0, 1e4, doc)


_SURFACE = {
    "command_property": Key("str", doc="the JSBSim property we write, -1..1"),
    "trim_property": Key("str", None, doc="where JSBSim's trimmer leaves this surface's trim"),
    "position_property": Key("str", None, doc="the surface position the aerodynamics use"),
    "norm_to_rad": Key("number", None, 0.0, math.pi),
    "limit_rad": Key("number", None, 0.0, math.pi),
    "rate_limit_rad_s": Key("number", None, 0.0, 1e3),
    "range_deg": Key("pair", None, -90.0, 90.0),
    "sign": Key("str", None, doc="a note of the sign convention"),
}

#: the JSBSim properties the backend writes (and its trim reads), per surface and the throttle
STANDARD_PROPERTIES = {
    "elevator": {"command_property": "fcs/elevator-cmd-norm", "trim_property": "fcs/pitch-trim-cmd-norm"},
    "aileron": {"command_property": "fcs/aileron-cmd-norm", "trim_property": "fcs/roll-trim-cmd-norm"},
    "rudder": {"command_property": "fcs/rudder-cmd-norm", "trim_property": "fcs/yaw-trim-cmd-norm"},
    "throttle": {"command_property": "fcs/throttle-cmd-norm"},
}

#: section -> key -> Key. ``surfaces`` holds the three surfaces, each with :data:`_SURFACE`'s keys.
SCHEMA: dict = {
    "": {
        "model": Key("str", None, doc="the JSBSim fdm_config name (default: the airframe's name)"),
        "stock": Key("bool", False, doc="a stock JSBSim airframe, its XML inside the jsbsim package"),
        "engine_start": Key("bool", False, doc="set propulsion/set-running before the trim (piston engines)"),
        "engine_start_after_ic": Key("bool", False, doc="start the engines after the initial conditions instead "
                                     "(some stock piston models trim only so; fwformation tune finds out)"),
        "prespin_propeller": Key("bool", True, doc="spin the propeller up before the trim (electric motors)"),
        "mass_kg": Key("number", None, 0.0, 1e6),
        "wing_span_m": Key("number", None, 0.0, 1e3),
        "wing_area_m2": Key("number", None, 0.0, 1e4),
        "mean_chord_m": Key("number", None, 0.0, 1e2),
        "trim_airspeeds_mps": Key("numbers", None, 0.0, 1e3),
    },
    "inertia_kg_m2": {"Jx": Key("number", None, 0.0, 1e9), "Jy": Key("number", None, 0.0, 1e9),
                      "Jz": Key("number", None, 0.0, 1e9), "Jxz": Key("number", None, -1e9, 1e9)},
    "throttle": {
        "command_property": Key("str"),
        "position_property": Key("str", None),
        "range": Key("pair", (0.0, 1.0), 0.0, 1.0),
        "max_shaft_power_W": Key("number", None, 0.0, 1e8),
        "thrust_time_constant_s": Key("number", None, 0.0, 60.0),
    },
    "limits": {
        "max_bank_rad": Key("number", REQUIRED, 0.0, math.radians(85.0)),
        "max_load_factor": Key("number", REQUIRED, 1.0, 20.0),
        "alpha_stall_rad": Key("number", REQUIRED, 0.0, 1.5),
        "alpha_clmax_rad": Key("number", None, 0.0, 1.5),
        "alpha_max_rad": Key("number", REQUIRED, 0.0, 1.5),
        "alpha_min_rad": Key("number", -0.1, -1.5, 0.0),
        "airspeed_envelope_mps": Key("pair", REQUIRED, 0.0, 1e3),
        "overspeed_mps": Key("number", None, 0.0, 1e3, "a fault beyond it; default 1.15 x the envelope's top"),
        "max_climb_rate_mps": Key("number", REQUIRED, 0.0, 1e3),
        "max_descent_rate_mps": Key("number", REQUIRED, 0.0, 1e3),
        "min_airspeed_mps": Key("number", None, 0.0, 1e3, "the 1 g level-flight minimum (the energy loop's "
                                "protection floor is this plus energy.airspeed_margin_mps)"),
        "climb_rate_table": Key("table", None, -1e3, 1e3, "[airspeed m/s, full-power climb m/s] pairs, increasing speeds"),
        "descent_rate_table": Key("table", None, -1e3, 1e3, "[airspeed m/s, idle descent that holds the speed m/s] pairs"),
    },
    # the energy inner loop (fwformation/backends/jsbsim/energy.py): every key optional here; what a file
    # leaves out comes from autopilot: (the gains both loops share) or the energy module's defaults
    "energy": {
        "schedule_airspeed_mps": Key("number", None, 0.0, 1e3, "the speed at which the surface gains hold as written"),
        "airspeed_margin_mps": Key("number", None, 0.0, 1e2, "the protection floor above limits.min_airspeed_mps"),
        "qbar_ref": Key("number", None, 0.0, 1e7, "Pa, instead of schedule_airspeed_mps"),
        **{k: _gain(None) for k in ("bank_kp", "bank_ff", "p_kp", "p_ki", "p_max", "beta_kp", "r_kd", "n_kp", "n_ki",
                                     "q_kd", "acc_ki", "acc_i_max", "alpha_kp", "v_bw", "vdot_max", "te_ff", "te_kp",
                                     "te_ki", "te_climb_lead", "w_speed", "dist_k", "climb_k", "us_k", "sched_lo",
                                     "sched_hi", "v_ff", "wind_ff", "air_ff", "elev_ff", "w_conflict",
                                     "w_edge")},
        "power_reserve": Key("number", None, 0.0, 0.9, "the fraction of the excess power (trim to full throttle, "
                             "and trim to idle) the DAG's root keeps for its followers; an agent keeps it times its "
                             "height in the DAG over the DAG's height (a leaf none)"),
        "parent_priority": Key("number", None, 0.0, 1.0, "how far the DAG's root moves its speed weight from "
                               "w_conflict to 2 (airspeed priority) while its throttle is saturated; an agent by its "
                               "height in the DAG over the DAG's height (a leaf not at all)"),
        "climb_reserve": Key("number", None, 0.0, 0.9, "the fraction of the full-power climb and idle descent the "
                             "DAG's root keeps out of its path-angle limits for its followers; an agent by its height "
                             "in the DAG over the DAG's height (a leaf none)"),
        "slip_max": Key("number", None, 0.0, 0.5, "rad, the sideslip the loop commands for its drag at the end of "
                        "slip_span below idle (a forward slip; 0: none)"),
        "slip_span": Key("number", None, 1e-3, 2.0, "throttle, how far below idle the command reaches slip_max (the "
                         "throttle whose thrust equals that sideslip's drag)"),
    },
    "autopilot": {
        "bank_kp": _gain(3.0, "1/s, bank angle -> roll rate"),
        "p_max": _gain(1.5, "rad/s, roll-rate command limit"),
        "p_kp": _gain(0.15), "p_ki": _gain(0.5),
        "n_kp": _gain(0.05), "n_ki": _gain(1.0), "q_kd": _gain(0.10),
        "beta_kp": _gain(0.5), "r_kd": _gain(0.3),
        "acc_ki": _gain(0.2, "1/s, integral action on the path's normal acceleration"),
        "acc_i_max": _gain(2.0, "m/s^2, its limit"),
        "thr_kp": _gain(0.4), "thr_ki": _gain(0.15), "thr_climb_ff": _gain(1.5),
        "thr_kd": _gain(0.0, "s, feedback on the along-path acceleration (engines that lag)"),
        "rate_p_kp": _gain(0.15), "rate_p_ki": _gain(0.5),
        "rate_q_kp": _gain(0.3), "rate_q_ki": _gain(1.0),
        "rate_r_kp": _gain(0.5), "rate_r_ki": _gain(0.5),
    },
}
_TRIM_ROW = ("airspeed_mps", "alpha_rad", "elevator_rad", "pitch_trim_norm", "roll_trim_norm", "throttle", "yaw_trim_norm")
_SURFACES = ("elevator", "aileron", "rudder")


def _line(node) -> int | None:
    return node.start_mark.line + 1 if node is not None else None


def _child(node, key):
    """The value node of ``key`` in a mapping node (None if absent or not a mapping)."""
    if isinstance(node, yaml.MappingNode):
        for k, v in node.value:
            if getattr(k, "value", None) == key:
                return v
    return None


class _Check:
    def __init__(self, file: str, root):
        self.file, self.root = file, root

    def fail(self, path: str, msg: str, node=None):
        where = f" (line {_line(node)})" if node is not None else ""
        raise AirframeError(f"{self.file}: {path}: {msg}{where}")

    def value(self, path, v, spec: Key, node):
        if spec.kind == "str":
            if not isinstance(v, str) or not v.strip():
                self.fail(path, f"must be a non-empty string, got {v!r:.60}", node)
            return v
        if spec.kind == "bool":
            if not isinstance(v, bool):
                self.fail(path, f"must be true or false, got {v!r:.60}", node)
            return v
        if spec.kind == "number":
            return self.number(path, v, spec, node)
        if spec.kind == "table":
            if not isinstance(v, list) or len(v) < 2 or not all(isinstance(r, list) and len(r) == 2 for r in v):
                self.fail(path, f"must be a list of two or more [airspeed, rate] pairs, got {v!r:.60}", node)
            rows = [tuple(self.number(f"{path}[{i}][{j}]", x, spec, node) for j, x in enumerate(r)) for i, r in enumerate(v)]
            if any(b[0] <= a[0] for a, b in zip(rows, rows[1:])):
                self.fail(path, "the airspeeds must increase from row to row", node)
            return [list(r) for r in rows]
        n = 2 if spec.kind == "pair" else None
        if not isinstance(v, list) or (n is not None and len(v) != n) or not v:
            self.fail(path, f"must be a list of {n or 'one or more'} numbers, got {v!r:.60}", node)
        out = tuple(self.number(f"{path}[{i}]", x, spec, node) for i, x in enumerate(v))
        if spec.kind == "pair" and not out[0] <= out[1]:
            self.fail(path, f"must be [low, high] with low <= high, got {list(out)}", node)
        return out

    def number(self, path, v, spec, node):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(path, f"must be a number, got {v!r:.60}", node)
        x = float(v)
        if not math.isfinite(x) or not spec.lo <= x <= spec.hi:
            self.fail(path, f"must be a finite number in [{spec.lo:g}, {spec.hi:g}], got {v!r:.60}", node)
        return x

    def section(self, path, data, node, schema: dict) -> dict:
        if not isinstance(data, dict):
            self.fail(path or "(top level)", f"must be a mapping, got {type(data).__name__}", node)
        out = {}
        for key, v in data.items():
            p = f"{path}.{key}" if path else str(key)
            if key not in schema:
                if path:
                    self.fail(p, f"unknown key (known: {', '.join(schema)})", _child(node, key))
                continue  # the top level's sections are checked by the caller
            if v is None and schema[key].default is None:
                continue
            out[key] = self.value(p, v, schema[key], _child(node, key))
        for key, spec in schema.items():
            if key in out:
                continue
            if spec.default is REQUIRED:
                self.fail(f"{path}.{key}" if path else key, "missing (required)", node)
            if spec.default is not None:
                out[key] = spec.default
        return out


def validate_airframe(data, file: str, root_node=None) -> dict:
    """Check an airframe's parsed YAML against :data:`SCHEMA` and return it with every default filled.

    Parameters
    ----------
    data : object
        What the YAML file parsed to.
    file : str
        The file's name, for the error lines.
    root_node : yaml.Node, optional
        The composed node tree of the same text, for line numbers in the errors.

    Raises
    ------
    AirframeError
        One line naming the file, the key path, what is wrong and (with ``root_node``) the line.
    """
    c = _Check(file, root_node)
    top = c.section("", data, root_node, SCHEMA[""])
    known = set(SCHEMA) | {"surfaces", "trims"} | set(SCHEMA[""])
    for key in data:
        if key not in known:
            c.fail(str(key), f"unknown key (known: {', '.join(sorted(known - {''}))})", _child(root_node, key))
    for sec in ("throttle", "limits", "autopilot", "inertia_kg_m2", "energy"):
        node = _child(root_node, sec)
        if sec not in data:
            if sec in ("throttle", "limits"):
                c.fail(sec, "missing section (required)", root_node)
            if sec in ("inertia_kg_m2", "energy"):
                continue
            top[sec] = c.section(sec, {}, node, SCHEMA[sec])
            continue
        top[sec] = c.section(sec, data[sec] if data[sec] is not None else {}, node, SCHEMA[sec])
    lim = top["limits"]
    if "overspeed_mps" not in lim:
        lim["overspeed_mps"] = 1.15 * lim["airspeed_envelope_mps"][1]
    if not lim["alpha_max_rad"] < lim["alpha_stall_rad"]:
        c.fail("limits.alpha_max_rad", f"must be below alpha_stall_rad ({lim['alpha_stall_rad']:g}), got "
               f"{lim['alpha_max_rad']:g}", _child(_child(root_node, "limits"), "alpha_max_rad"))
    surf = data.get("surfaces")
    snode = _child(root_node, "surfaces")
    if not isinstance(surf, dict):
        c.fail("surfaces", "missing section (required): elevator, aileron and rudder", snode or root_node)
    top["surfaces"] = {}
    for name, sd in surf.items():
        if name not in _SURFACES:
            c.fail(f"surfaces.{name}", f"unknown surface (known: {', '.join(_SURFACES)})", _child(snode, name))
        top["surfaces"][name] = c.section(f"surfaces.{name}", sd, _child(snode, name), _SURFACE)
    for name in _SURFACES:
        if name not in top["surfaces"]:
            c.fail(f"surfaces.{name}", "missing (required)", snode)
    # the backend writes JSBSim's own FCS inputs, which FGFCS binds for every aircraft: a file that names another
    # property would look as if it were written there, and it is not (found by fuzzing: a throttle on ../../x)
    fixed = [(f"surfaces.{n}.{k}", top["surfaces"][n].get(k), _child(_child(snode, n), k), v)
             for n in _SURFACES for k, v in STANDARD_PROPERTIES[n].items()]
    fixed.append(("throttle.command_property", top["throttle"].get("command_property"), _child(_child(root_node, "throttle"),
                  "command_property"), STANDARD_PROPERTIES["throttle"]["command_property"]))
    for path, got, nd, want in fixed:
        if got is not None and got.strip() != want:
            c.fail(path, f"must be {want}: the 6-DOF backend writes JSBSim's standard FCS input, which every JSBSim "
                   f"aircraft has; got {got!r:.60}", nd)
    trims = data.get("trims")
    if trims is not None:
        tnode = _child(root_node, "trims")
        if not isinstance(trims, list):
            c.fail("trims", f"must be a list of trim points, got {type(trims).__name__}", tnode)
        rows = []
        for i, row in enumerate(trims):
            rn = tnode.value[i] if isinstance(tnode, yaml.SequenceNode) and i < len(tnode.value) else tnode
            schema = {k: Key("number", REQUIRED if k in ("airspeed_mps", "throttle") else None, -1e3, 1e3) for k in _TRIM_ROW}
            rows.append(c.section(f"trims[{i}]", row, rn, schema))
        top["trims"] = rows
    return top


def parse_airframe_text(text: str, file: str) -> dict:
    """Parse and validate an airframe's YAML text (the scenarios' bounded loader: aliases, depth, integer
    digits and duplicate keys checked before anything is built); see :func:`validate_airframe`."""
    from fwformation.config.yamlread import BoundedLoader, YamlLimitError, check_graph

    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml when present: the same safe subset
    try:
        node = yaml.compose(text, Loader=loader)  # noqa: S506 - a safe loader
        if node is not None:
            check_graph(node)
        data = yaml.load(text, Loader=BoundedLoader)  # noqa: S506 - the safe loader, bounded
    except YamlLimitError as exc:
        raise AirframeError(f"{file}: {exc}") from None
    except yaml.YAMLError as exc:
        raise AirframeError(f"{file}: not valid YAML: {' '.join(str(exc).split())}") from None
    if data is None:
        raise AirframeError(f"{file}: empty airframe file")
    return validate_airframe(data, file, node)
