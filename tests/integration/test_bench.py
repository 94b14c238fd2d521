"""Smoke test of tools/bench.py: it runs with tiny sizes and writes the figures it promises.

No timed assertions (shared, noisy machines): only that the run succeeds, the
JSON has every section and key, and every figure is a positive number.
"""

from __future__ import annotations

import json
import math
import statistics
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow


TOOL = Path(__file__).resolve().parents[2] / "tools" / "bench.py"


def _positive(x):
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x > 0


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "bench.json"
    r = subprocess.run([sys.executable, str(TOOL), "--quick", "--json", str(out)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(out.read_text()), r.stdout


def test_sections_and_machine(bench):
    res, text = bench
    for key in ("machine", "config", "kinematic", "paper_10_table1", "cli", "memory", "jsbsim", "knowledge", "targets"):
        assert key in res, key
    m = res["machine"]
    assert m["cpu"] and m["cores"] >= 1 and m["python"] and m["numpy"] and m["numba"]
    assert res["config"]["quick"] is True and res["config"]["repeats"] >= 1
    for heading in ("Kinematic", "paper_10_table1", "CLI start-up", "Peak memory", "JSBSim", "Links and estimators"):
        assert heading in text


def test_kinematic_figures(bench):
    res, _ = bench
    rows = res["kinematic"]
    assert [r["n"] for r in rows] == sorted(r["n"] for r in rows) and len(rows) >= 2
    for r in rows:
        for k in ("median_s", "setup_s", "loop_s", "agent_steps_per_s", "us_per_agent_step",
                  "agent_steps_per_s_whole_call", "cpu_s", "agent_steps_per_cpu_s"):
            assert _positive(r[k]), (r["n"], k, r[k])
        assert r["steps"] >= 2 and len(r["times_s"]) == r["runs"]
        # the figures follow from the raw times the JSON records, recomputed here
        assert r["median_s"] == pytest.approx(statistics.median(r["times_s"]))
        assert r["agent_steps_per_s_whole_call"] == pytest.approx(r["n"] * r["steps"] / statistics.median(r["times_s"]))
        # the loop is timed inside the call it belongs to: never longer, never more steps
        assert r["loop_s"] <= r["median_s"] and 1 <= r["loop_steps"] <= r["steps"]
        assert r["agent_steps_per_s"] >= r["agent_steps_per_s_whole_call"] * r["loop_steps"] / r["steps"] * (1 - 1e-9)
        assert r["setup_s"] < r["median_s"]  # a 1-step call costs less than a K-step one


def test_paper_cli_memory(bench):
    res, _ = bench
    p = res["paper_10_table1"]
    for k in ("numba_s", "numba_cpu_s", "realtime_factor", "numpy_s_scaled", "numpy_over_numba"):
        assert _positive(p[k]), k
    assert p["agents"] == 10
    c = res["cli"]
    for k in ("python_startup_s", "help_s", "check_s", "help_over_python"):
        assert _positive(c[k]), k
    mm = res["memory"]
    for k in ("peak_bytes", "recording_bytes", "peak_bytes_per_1000_agents", "recording_bytes_per_1000_agents_per_step"):
        assert _positive(mm[k]), k
    assert mm["peak_bytes"] >= mm["recording_bytes"]  # the recording lives inside the traced peak


def test_jsbsim_figures(bench):
    res, _ = bench
    j = res["jsbsim"]
    assert j["rate_hz"] == 120.0 and j["rows"]
    assert _positive(j["load_and_trim_s_per_aircraft"])
    for r in j["rows"]:
        assert _positive(r["bare_s_per_aircraft_step"]) and _positive(r["bare_level_equator_s_per_aircraft_step"])
        assert r["bare_fleet"] == "the co-simulation's aircraft (backend start)", r["bare_fleet"]
        assert j["cosim_available"] and r["cosim_error"] is None, r["cosim_error"]
        for k in ("cosim_s_per_aircraft_step", "cosim_over_bare", "cosim_40hz_s_per_aircraft_step", "cosim_40hz_over_bare",
                  "cosim_over_bare_fastest"):
            assert _positive(r[k]), (r["n"], k, r[k])


def test_links_and_estimators_figures(bench):
    res, _ = bench
    kin = res["knowledge"]["kinematic"]
    assert set(kin["variants"]) == {"links", "sensors", "links+sensors"}
    for v in kin["variants"].values():
        for k in ("loop_s_per_step", "whole_s_per_step", "loop_ratio", "whole_ratio", "loop_ratio_fastest"):
            assert _positive(v[k]), k
    rows = res["knowledge"]["jsbsim"]["rows"]
    assert set(rows) == {"co-sim", "links", "links+sensors"}
    for r in rows.values():
        assert _positive(r["over_bare"]) and _positive(r["s_per_aircraft_step"])


def test_swarm_generator_is_a_valid_feasible_scenario():
    sys.path.insert(0, str(TOOL.parent))
    try:
        from bench import swarm_scenario
    finally:
        sys.path.remove(str(TOOL.parent))
    from fwformation.formation.ideal import check_scenario

    from fwformation.backends import get_backend
    from fwformation.sim.loop import simulate

    for n in (1, 10, 57, 1000):
        scn = swarm_scenario(n, duration=1.0)
        assert scn.dag.n == n
        if n >= 10:
            assert any(len(p) == 2 for p in scn.dag.parents)  # some two-parent nodes
            assert 2 < len(scn.dag.levels) <= 7  # shallow whatever n (see swarm_dict)
        if n < 1000:
            assert check_scenario(scn).feasible
    # the benchmark times a formation that flies: it converges, nothing saturates at the end
    rec = simulate(swarm_scenario(57, duration=20.0), get_backend("kinematic"))
    assert rec.status == "ok"
    assert rec.pos_err_m[-1].max() < 0.01 * rec.pos_err_m[0].max()
    assert not rec.active[-1].any()


@pytest.mark.jsbsim
def test_bare_loop_flies_where_the_cosimulation_flies():
    """The bare JSBSim loop's aircraft are the co-simulation's own, in their slots: the same place, height,
    airspeed and heading as the backend's start gives them (a bare loop at 0 N 0 E runs ~5 % faster)."""
    sys.path.insert(0, str(TOOL.parent))
    try:
        import bench as B
    finally:
        sys.path.remove(str(TOOL.parent))
    from fwformation.backends import get_backend
    from fwformation.constants import FT_M, ORIGIN_LAT_DEG, ORIGIN_LON_DEG
    from fwformation.formation.ideal import initial_configurations

    be_bare, runs = B._bare_fleet(3)
    scn = B._cosim_scenario(3, 1.0)
    be = get_backend("jsbsim")
    try:
        be.start(scn, initial_configurations(scn))
        assert len(runs) == 3
        for fb, fc in zip(be_bare.fdms, be.fdms):
            for prop in ("position/lat-geod-deg", "position/long-gc-deg", "position/h-sl-ft", "velocities/vt-fps",
                         "attitude/psi-deg"):
                assert fb[prop] == pytest.approx(fc[prop], rel=1e-12, abs=1e-9), prop
            assert fb["position/lat-geod-deg"] == pytest.approx(ORIGIN_LAT_DEG, abs=0.01)
            assert fb["position/long-gc-deg"] == pytest.approx(ORIGIN_LON_DEG, abs=0.01)
            assert fb["velocities/vt-fps"] * FT_M == pytest.approx(23.0, abs=0.5)
    finally:
        be.close()
        be_bare.close()
