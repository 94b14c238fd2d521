"""The airframe YAML schema: every shipped file passes, defaults come from the schema, and each kind of
bad input is one line naming the file, the key path and the line."""

from __future__ import annotations

from pathlib import Path

import pytest

from fwformation.config.airframe import SCHEMA, parse_airframe_text
from fwformation.errors import AirframeError, InputError

REPO = Path(__file__).resolve().parents[2]
SHIPPED = sorted((REPO / "aircraft").rglob("*.yaml"))

MINIMAL = """\
surfaces:
  elevator: {command_property: fcs/elevator-cmd-norm}
  aileron: {command_property: fcs/aileron-cmd-norm}
  rudder: {command_property: fcs/rudder-cmd-norm}
throttle: {command_property: fcs/throttle-cmd-norm}
limits:
  max_bank_rad: 0.5
  max_load_factor: 2.0
  alpha_stall_rad: 0.3
  alpha_max_rad: 0.2
  airspeed_envelope_mps: [20, 40]
  max_climb_rate_mps: 3
  max_descent_rate_mps: 3
"""


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_every_shipped_airframe_validates_and_keeps_its_own_values(path):
    import yaml

    raw = yaml.safe_load(path.read_text())
    data = parse_airframe_text(path.read_text(), str(path))
    for sec in ("limits", "autopilot", "energy"):
        for k, v in (raw.get(sec) or {}).items():
            got = data[sec][k]
            if isinstance(v, list) and v and isinstance(v[0], list):  # a table: [airspeed, rate] rows
                assert [list(r) for r in got] == [pytest.approx(r) for r in v], (sec, k)
                continue
            assert (list(got) if isinstance(got, tuple) else got) == pytest.approx(v), (sec, k)


def test_defaults_come_from_the_schema():
    data = parse_airframe_text(MINIMAL, "mini.yaml")
    for k, spec in SCHEMA["autopilot"].items():
        assert data["autopilot"][k] == spec.default
    assert data["limits"]["overspeed_mps"] == pytest.approx(1.15 * 40)  # derived from the envelope
    assert data["limits"]["alpha_min_rad"] == SCHEMA["limits"]["alpha_min_rad"].default
    assert data["prespin_propeller"] is True and data["stock"] is False


@pytest.mark.parametrize("edit, path, says", [
    (("max_bank_rad: 0.5", "max_bank_rad: fast"), "limits.max_bank_rad", "must be a number"),
    (("max_bank_rad: 0.5", "max_bank_rad: 2.0"), "limits.max_bank_rad", "in [0, "),
    (("max_bank_rad: 0.5", "max_bank_rad: .nan"), "limits.max_bank_rad", "finite"),
    (("  max_load_factor: 2.0\n", ""), "limits.max_load_factor", "missing (required)"),
    (("airspeed_envelope_mps: [20, 40]", "airspeed_envelope_mps: [40, 20]"), "limits.airspeed_envelope_mps", "low <= high"),
    (("airspeed_envelope_mps: [20, 40]", "airspeed_envelope_mps: 30"), "limits.airspeed_envelope_mps", "list of 2"),
    (("alpha_max_rad: 0.2", "alpha_max_rad: 0.35"), "limits.alpha_max_rad", "below alpha_stall_rad"),
    (("  max_climb_rate_mps: 3", "  max_climb_rate_mps: 3\n  max_clime_rate_mps: 3"), "limits.max_clime_rate_mps", "unknown key"),
    (("  rudder: {command_property: fcs/rudder-cmd-norm}\n", ""), "surfaces.rudder", "missing"),
    (("  rudder:", "  ruder:"), "surfaces.ruder", "unknown surface"),
    (("throttle: {command_property: fcs/throttle-cmd-norm}", "throttle: {command_property: 3}"), "throttle.command_property", "non-empty string"),
    (("surfaces:", "colour: red\nsurfaces:"), "colour", "unknown key"),
    (("surfaces:", "energy: {power_reserve: 1.0}\nsurfaces:"), "energy.power_reserve", "in [0, "),
    (("surfaces:", "energy: {parent_priority: -0.5}\nsurfaces:"), "energy.parent_priority", "in [0, "),
    (("surfaces:", "energy: {climb_reserve: lots}\nsurfaces:"), "energy.climb_reserve", "must be a number"),
    (("surfaces:", "energy: {slip_max: 0.8}\nsurfaces:"), "energy.slip_max", "in [0, "),
    (("surfaces:", "energy: {slip_span: 0}\nsurfaces:"), "energy.slip_span", "in [0.001, "),
    # the backend writes JSBSim's standard FCS inputs: another name would be written nowhere, silently
    (("throttle: {command_property: fcs/throttle-cmd-norm}", "throttle: {command_property: ../../../x}"),
     "throttle.command_property", "must be fcs/throttle-cmd-norm"),
    (("  rudder: {command_property: fcs/rudder-cmd-norm}", "  rudder: {command_property: fcs/rudder-cmd}"),
     "surfaces.rudder.command_property", "must be fcs/rudder-cmd-norm"),
])
def test_bad_input_is_one_line_with_the_key_path_and_line(edit, path, says):
    text = MINIMAL.replace(*edit)
    assert text != MINIMAL
    with pytest.raises(AirframeError) as info:
        parse_airframe_text(text, "bad.yaml")
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(f"bad.yaml: {path}: ") and says in msg, msg
    assert "(line " in msg
    assert isinstance(info.value, InputError)  # exit code 2 at the CLI


def test_not_yaml_and_empty_files_are_one_line():
    for text, says in (("a: [1, 2", "not valid YAML"), ("", "empty airframe file"), ("- 1\n- 2\n", "must be a mapping")):
        with pytest.raises(AirframeError, match=says) as info:
            parse_airframe_text(text, "x.yaml")
        assert "\n" not in str(info.value)


def test_an_airframe_file_is_read_within_the_scenarios_bounds():
    """Found by fuzzing: airframe files went through plain PyYAML, so a 400-digit integer was an internal error
    (OverflowError, exit 4) and a key given twice silently took its second value."""
    bomb = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"{c}: &{c} [{', '.join([f'*{p}'] * 9)}]\n" for p, c in zip("abcdefgh", "bcdefghi"))
    for text, says in ((MINIMAL.replace("max_bank_rad: 0.5", "max_bank_rad: " + "9" * 400), "an integer of 400 digits"),
                       (MINIMAL.replace("max_bank_rad: 0.5", "max_bank_rad: 0.5\n  max_bank_rad: 0.7"),
                        "duplicate key 'max_bank_rad'"),
                       (bomb + MINIMAL, "more than")):
        with pytest.raises(AirframeError, match=says) as info:
            parse_airframe_text(text, "x.yaml")
        assert "\n" not in str(info.value) and str(info.value).startswith("x.yaml: "), info.value


def test_a_bad_airframe_file_through_the_cli_exits_2(tmp_path, capsys, monkeypatch):
    from fwformation.backends.jsbsim import airframe as af_mod

    from helpers import SMALL, run_cli, write

    root = tmp_path / "aircraft" / "broken"
    root.mkdir(parents=True)
    (root / "broken.yaml").write_text(MINIMAL.replace("max_bank_rad: 0.5", "max_bank_rad: -1"))
    monkeypatch.setattr(af_mod, "bundled_dir", lambda kind: tmp_path / kind)
    scn = write(tmp_path, SMALL + "backend: {aircraft: broken}\n")
    code, _, err = run_cli(capsys, "check", scn, "--backend", "jsbsim")
    assert code == 2, err
    line = [ln for ln in err.splitlines() if ln.startswith("error:")]
    assert len(line) == 1 and "limits.max_bank_rad" in line[0] and "(line " in line[0], err
    import os

    fifo = tmp_path / "pipe.yaml"
    os.mkfifo(fifo)  # an airframe file given by path: a plain open would block for ever
    scn = write(tmp_path, SMALL + f"backend: {{aircraft: {fifo}}}\n")
    code, _, err = run_cli(capsys, "check", scn, "--backend", "jsbsim")
    assert code == 2 and err.count("\n") == 1 and err.startswith("error: "), err


def test_every_energy_gain_can_be_set_in_an_airframe_file_and_reaches_the_loop():
    # the schema (config/, below backends/) lists the energy section's keys by hand: every gain of the loop must be
    # among them, or a file could not set it (an unknown key, exit 2) while the loop has it
    from fwformation.backends.jsbsim.energy import DEFAULTS, GAINS, energy_gains

    assert set(GAINS) <= set(SCHEMA["energy"])
    import yaml

    shipped = yaml.safe_load((REPO / "aircraft" / "aerosonde" / "aerosonde.yaml").read_text(encoding="utf-8"))
    for name in ("w_edge", "w_conflict", "air_ff", "elev_ff", "power_reserve", "parent_priority", "climb_reserve"):
        value = DEFAULTS[name] + 0.25
        edited = dict(shipped, energy=dict(shipped.get("energy") or {}, **{name: value}))
        data = parse_airframe_text(yaml.safe_dump(edited), "x.yaml")
        assert energy_gains(data)[name] == value
