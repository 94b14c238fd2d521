"""Bad input: every invalid scenario exits 2 with one line `error: FILE: key: what is wrong`."""

from __future__ import annotations

import pytest

from fwformation.config.scenario import ScenarioError, load_scenario

from helpers import SMALL, run_cli, write


def _expect_error(capsys, tmp_path, text, key, words, command="check"):
    path = write(tmp_path, text)
    code, out, err = run_cli(capsys, command, path, *(["--no-plots", "--out", tmp_path / "o"] if command == "run" else []))
    assert code == 2, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert lines[0].startswith(f"error: {path}: {key}"), lines[0]
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


BAD = [
    # (description, replace this, with that, expected key path, words in the message)
    ("unknown top key", "dt: 0.02", "dt: 0.02\nspeed: 3", "speed", ["unknown key"]),
    ("unknown agent key", "{id: L, parents: []}", "{id: L, parents: [], colour: red}", "agents[0].colour", ["unknown key"]),
    ("wrong type", "duration: 2.0", "duration: two", "duration", ["must be a number"]),
    ("negative dt", "dt: 0.02", "dt: -0.02", "dt", ["must be positive"]),
    ("negative duration", "duration: 2.0", "duration: -2.0", "duration", ["must be positive"]),
    ("zero dt", "dt: 0.02", "dt: 0", "dt", ["must be positive"]),
    ("not whole steps", "dt: 0.02", "dt: 0.03", "duration", ["whole number of steps"]),
    ("cycle", "{id: L, parents: []}", "{id: L, parents: []}\n  - {id: A, parents: [B], offset: [1, 0, 0]}\n  - {id: B, parents: [A], offset: [1, 0, 0]}", "agents[", ["cycle", "A -> B -> A"]),
    ("unknown parent", "parents: [L], offset: [-15, -15, 0]", "parents: [X], offset: [-15, -15, 0]", "agents[1].parents[0]", ["unknown parent 'X'"]),
    ("two roots", "{id: F1, parents: [L], offset: [-15, -15, 0],", "{id: F1, parents: [],", "agents", ["several roots"]),
    ("weights wrong length", "weights: [0.5]", "weights: [0.5, 0.5]", "agents[2].weights", ["list of 1 numbers"]),
    ("weights outside [0, 1]", "weights: [0.5]", "weights: [1.5]", "agents[2].weights[0]", ["must be <= 1"]),
    ("not arithmetic", "omega: [-0.01, 0.0, 0.1]", "omega: [\"__import__('os').system('true')\", 0.0, 0.1]", "reference.omega[0]", ["unknown function"]),
    ("attribute access", "omega: [-0.01, 0.0, 0.1]", "omega: [\"t.real\", 0.0, 0.1]", "reference.omega[0]", ["Attribute is not allowed"]),
    ("unknown name", "omega: [-0.01, 0.0, 0.1]", "omega: [\"x*t\", 0.0, 0.1]", "reference.omega[0]", ["unknown name 'x'"]),
    ("omega of 2", "omega: [-0.01, 0.0, 0.1]", "omega: [0.0, 0.1]", "reference.omega", ["list of 3"]),
    ("limits v order", "v: [14, 26]", "v: [26, 14]", "limits.follower.v", ["0 < lo < hi"]),
    ("offset of 2", "offset: [-10, 10, 0]", "offset: [-10, 10]", "agents[2].offset", ["list of 3 numbers"]),
    ("root with offset", "{id: L, parents: []}", "{id: L, parents: [], offset: [1, 2, 3]}", "agents[0].offset", ["root"]),
    ("non-positive speed", "v: 20.0", "v: \"20 - 20*t\"", "reference.v", ["must stay positive"]),
    ("duplicate key", "dt: 0.02", "dt: 0.02\ndt: 0.01", "", ["duplicate key 'dt'", "(line 4)"]),
    ("backend inner loop", "dt: 0.02", "dt: 0.02\nbackend: {inner_loop: fly}", "backend.inner_loop", ["must be one of path, energy, rate"]),
    ("backend fdm rate", "dt: 0.02", "dt: 0.02\nbackend: {fdm_hz: -5}", "backend.fdm_hz", ["must be positive"]),
    ("backend unknown key", "dt: 0.02", "dt: 0.02\nbackend: {fdm: 100}", "backend.fdm", ["unknown key"]),
    ("turbulence", "dt: 0.02", "dt: 0.02\nenvironment: {turbulence: extreme}", "environment.turbulence", ["none, light, moderate, severe"]),
    ("wind of 2", "dt: 0.02", "dt: 0.02\nenvironment: {wind_ned: [0, 5]}", "environment.wind_ned", ["list of 3 numbers"]),
    ("agent aircraft", "{id: L, parents: []}", "{id: L, parents: [], aircraft: 7}", "agents[0].aircraft", ["airframe name"]),
    ("segments without until", "omega: [-0.01, 0.0, 0.1]", "segments: [{omega: [0, 0, 0]}, {omega: [0, 0, 0.1]}]", "reference.segments[0].until", ["only the last segment"]),
    # found by fuzzing: each ran on, and a denormal rate crashed it (exit 4), a huge FDM rate stepped for ever and a
    # latency of years was refused only as the memory of "the recording"
    ("backend fdm rate too high", "dt: 0.02", "dt: 0.02\nbackend: {fdm_hz: 1.0e+9}", "backend.fdm_hz", ["must be <= 10000"]),
    ("a denormal attitude rate", "dt: 0.02", "dt: 0.02\nsensors: {attitude: {sigma_deg: 0.5, rate_hz: 5.0e-324}}",
     "sensors.attitude.rate_hz", ["must be >= 1e-06"]),
    ("a denormal GNSS rate", "dt: 0.02", "dt: 0.02\nsensors: {gnss: {rate_hz: 5.0e-324}}", "sensors.gnss.rate_hz",
     ["must be >= 1e-06"]),
    ("a latency of years", "dt: 0.02", "dt: 0.02\nlinks: {latency_s: 1.0e+8, timeout_s: 2.0e+8}", "links.latency_s",
     ["must be <= 3600"]),
    ("an edge's jitter of years", "dt: 0.02", "dt: 0.02\nlinks: {timeout_s: 2.0e+8, edges: [{from: L, to: F1, jitter_s: 1.0e+8}]}",
     "links.edges[0].jitter_s", ["must be <= 3600"]),
]


@pytest.mark.parametrize("desc,old,new,key,words", BAD, ids=[b[0] for b in BAD])
def test_bad_scenario_one_line_exit_2(capsys, tmp_path, desc, old, new, key, words):
    assert old in SMALL
    _expect_error(capsys, tmp_path, SMALL.replace(old, new, 1), key, words)


def test_bad_scenario_on_run_too(capsys, tmp_path):
    line = _expect_error(capsys, tmp_path, SMALL.replace("dt: 0.02", "dt: -1"), "dt", ["positive"], command="run")
    assert not (tmp_path / "o" / "summary.json").exists(), line


def test_line_numbers_are_reported(capsys, tmp_path):
    line = _expect_error(capsys, tmp_path, SMALL.replace("dt: 0.02", "dt: fast"), "dt", ["must be a number"])
    assert line.endswith("(line 3)")


def test_yaml_syntax_error(capsys, tmp_path):
    line = _expect_error(capsys, tmp_path, SMALL.replace("agents:", "agents: [", 1), "", ["YAML"])
    assert "(line" in line


def test_missing_file(capsys, tmp_path):
    missing = tmp_path / "nope.yaml"
    code, _, err = run_cli(capsys, "check", missing)
    assert code == 2 and err.strip() == f"error: {missing}: no such file"


def test_yaml_tags_are_not_constructed(capsys, tmp_path):
    # a python object tag must be refused by the safe loader, not executed
    _expect_error(capsys, tmp_path, SMALL.replace("name: small", "name: !!python/object/apply:os.system ['true']"), "", ["YAML"])


def test_infeasible_offset_check_exits_1_and_run_refuses(capsys, tmp_path):
    # 120 m to the side of a 0.1 rad/s turn at 20 m/s: the slot would need 8 m/s, below v_min = 14
    text = SMALL.replace("offset: [-15, -15, 0]", "offset: [0, 120, 0]")
    path = write(tmp_path, text)
    code, out, err = run_cli(capsys, "check", path)
    assert code == 1
    assert "INFEASIBLE" in out and "below v_min = 14" in out
    code, out, err = run_cli(capsys, "run", path, "--no-plots", "--out", tmp_path / "o")
    assert code == 2
    assert err.strip().startswith(f"error: {path}: agents[1]: F1 is infeasible: the slot needs")
    assert len(err.strip().splitlines()) == 1


def test_identity_attitude_that_corollary_1_rejects(capsys, tmp_path):
    # on a turn (omega_x != 0) an identity slot with a lateral offset slips sideways
    text = SMALL.replace("offset: [-15, -15, 0],", "offset: [-15, -15, 0], attitude: identity,")
    code, out, _ = run_cli(capsys, "check", write(tmp_path, text))
    assert code == 1 and "attitude: identity is not feasible" in out


def test_load_scenario_values(tmp_path):
    scn = load_scenario(write(tmp_path, SMALL))
    assert scn.n_steps == 100 and scn.dt_s == 0.02
    assert scn.dag.ids == ("L", "F1", "F2") and scn.dag.parents[2] == (0, 1)
    assert scn.agents[2].weights == (0.5,)
    assert scn.limits_of(0).v_max_mps == 21 and scn.limits_of(2).v_min_mps == 14
    assert scn.reference.twist(1.0) == pytest.approx([-0.01, 0, 0.1, 20, 0, 0])


def test_table1_segments_first_match_wins():
    from fwformation.config.scenario import bundled_dir

    scn = load_scenario(bundled_dir("scenarios") / "paper_10_table1.yaml")
    import numpy as np

    ts = np.array([5.0, 20.0, 25.0, 40.0, 52.5, 55.0, 80.0])
    w = scn.reference.twist(ts)[:, :3]
    expect = [
        [0, -0.15 * np.sin(0.1 * np.pi * 5), 0],
        [0, -0.15 * np.sin(0.1 * np.pi * 20), 0],  # t = 20 belongs to the first row (0 <= t <= 20)
        [0, 0, -0.25 * np.sin(0.1 * np.pi * 5)],
        [0, 0, 0],
        [0.1 * np.sin(0.1 * np.pi * 2.5), 0.15 * np.sin(0.1 * np.pi * 2.5), 0.2 * np.sin(0.1 * np.pi * 2.5)],
        [0.1 * np.sin(0.1 * np.pi * 5), 0.15 * np.sin(0.1 * np.pi * 5), 0.2 * np.sin(0.1 * np.pi * 5)],
        [0.1, 0.15, 0.2],
    ]
    assert w == pytest.approx(np.array(expect), abs=1e-15)


def test_scenario_error_carries_path_and_line(tmp_path):
    with pytest.raises(ScenarioError) as ei:
        load_scenario(write(tmp_path, SMALL.replace("kp: 0.8", "kp: -1")))
    assert ei.value.path == "controller.kp" and ei.value.line == 8
