"""End-to-end runs through the CLI with their outputs checked."""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from fwformation.io.report import CSV_HEADER

from helpers import SMALL, nan_backend, run_cli, write

HEADER_START = "t,agent,x,y,z,roll,pitch,yaw,cmd_wx,cmd_wy,cmd_wz,cmd_v,pos_err_m,att_err_rad"


def _read_csv(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


def test_run_writes_csv_summary_and_plots(capsys, tmp_path):
    out = tmp_path / "out"
    code, stdout, err = run_cli(capsys, "run", write(tmp_path, SMALL), "--out", out)
    assert code == 0, err
    names = sorted(p.name for p in out.iterdir())
    assert names == ["errors.png", "kinematic.csv", "projections.png", "relative.png", "summary.json", "trajectories.png"]
    for png in ("errors.png", "trajectories.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    header, rows = _read_csv(out / "kinematic.csv")
    assert ",".join(header).startswith(HEADER_START)
    assert ",".join(header) == CSV_HEADER
    assert len(rows) == 101 * 3  # (duration/dt + 1) steps x 3 agents
    assert [r[1] for r in rows[:3]] == ["L", "F1", "F2"]
    data = np.array([[float(x) for x in (r[:1] + r[2:])] for r in rows])
    t = data[:, 0].reshape(101, 3)
    assert np.allclose(t[:, 0], np.arange(101) * 0.02)
    # commands respect the limits: |omega| <= alpha, v within [lo, hi]
    cmd = data[:, 7:11].reshape(101, 3, 4)
    assert np.all(np.linalg.norm(cmd[:, 1:, :3], axis=-1) <= 0.5 + 1e-9)
    assert np.all((cmd[:, 1:, 3] >= 14 - 1e-9) & (cmd[:, 1:, 3] <= 26 + 1e-9))
    summary = json.loads((out / "summary.json").read_text())
    kin = summary["backends"]["kinematic"]
    assert kin["status"] == "ok" and kin["rows"] == 303
    assert set(kin["followers"]) == {"F1", "F2"}
    # every metric of the summary agrees with a recomputation from the CSV it describes (9 digits there)
    pe = data[:, 11].reshape(101, 3)
    ae = data[:, 12].reshape(101, 3)
    for k, aid in ((1, "F1"), (2, "F2")):
        _metrics_match_csv(kin["followers"][aid], t[:, 0], pe[:, k], ae[:, k], data[:, 13].reshape(101, 3)[:, k])
    assert "F1" in stdout and stdout.strip().splitlines()[-1] == f"outputs: {out}/ (kinematic.csv, trajectories.png, " \
        "projections.png, relative.png, errors.png, summary.json)"


def _metrics_match_csv(m, t, pe, ae, sat):
    """The summary's metrics of one follower from its CSV columns, computed here independently."""
    n = len(pe)
    assert m["pos_err_rms_m"] == pytest.approx(math.sqrt(sum(x * x for x in pe) / n), rel=1e-6)
    second = pe[n // 2:]
    assert m["pos_err_rms_2nd_half_m"] == pytest.approx(math.sqrt(sum(x * x for x in second) / len(second)), rel=1e-6)
    assert m["pos_err_max_m"] == pytest.approx(max(pe), rel=1e-6)
    assert m["pos_err_final_m"] == pytest.approx(pe[-1], rel=1e-6)
    assert m["att_err_final_deg"] == pytest.approx(ae[-1] * 180.0 / math.pi, rel=1e-6)
    last_above = max((i for i in range(n) if pe[i] >= 1.0), default=None)
    expect = t[0] if last_above is None else (None if last_above == n - 1 else t[last_above + 1])
    assert m["time_to_1m_s"] == (None if expect is None else pytest.approx(expect, abs=1e-9))
    assert m["saturated_frac"] == pytest.approx(sum(sat) / n, abs=1e-12)


def test_metrics_of_a_converging_saturating_run_match_the_csv(capsys, tmp_path):
    """Long enough to fall below 1 m, with a bound that saturates: time_to_1m_s and saturated_frac not trivial."""
    out = tmp_path / "o"
    text = SMALL.replace("duration: 2.0", "duration: 6.0").replace("follower: {alpha: 0.5, v: [14, 26]}",
                                                                    "follower: {alpha: 0.3, v: [17, 24]}")
    code, _, err = run_cli(capsys, "run", write(tmp_path, text), "--out", out, "--no-plots")
    assert code == 0, err
    _, rows = _read_csv(out / "kinematic.csv")
    data = np.array([[float(x) for x in (r[:1] + r[2:])] for r in rows]).reshape(301, 3, 20)
    fol = json.loads((out / "summary.json").read_text())["backends"]["kinematic"]["followers"]
    assert fol["F1"]["time_to_1m_s"] is not None and fol["F1"]["saturated_frac"] > 0  # the cases worth checking
    for k, aid in ((1, "F1"), (2, "F2")):
        _metrics_match_csv(fol[aid], data[:, k, 0], data[:, k, 11], data[:, k, 12], data[:, k, 13])


def test_error_columns_match_an_independent_slot_computation(capsys, tmp_path):
    """pos_err of a one-parent follower = |p_F - (p_L + R_L p_bar)| from the CSV's own poses."""
    from fwformation.geometry.frames import euler_to_R

    out = tmp_path / "o"
    code, _, err = run_cli(capsys, "run", write(tmp_path, SMALL), "--out", out, "--no-plots")
    assert code == 0, err
    _, rows = _read_csv(out / "kinematic.csv")
    L = [r for r in rows if r[1] == "L"]
    F = [r for r in rows if r[1] == "F1"]
    for rl, rf in zip(L[::10], F[::10]):
        pl = np.array(rl[2:5], float)
        RL = euler_to_R(*np.array(rl[5:8], float))
        pf = np.array(rf[2:5], float)
        expect = np.linalg.norm(pf - (pl + RL @ np.array([-15.0, -15.0, 0.0])))
        assert float(rf[12]) == pytest.approx(expect, rel=1e-6, abs=1e-6)


def test_bundled_scenario_by_name_from_anywhere(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = run_cli(capsys, "run", "paper_5_line", "--duration", "0.5", "--no-plots")
    assert code == 0, err
    assert (tmp_path / "out" / "paper-5-line" / "kinematic.csv").is_file()


def test_check_bundled_scenarios_are_feasible(capsys):
    for name in ("paper_5_line", "paper_5_helix", "paper_10_table1"):
        code, out, err = run_cli(capsys, "check", name)
        assert code == 0, (name, out, err)
        # the verdict line exactly ("feasible" is also in "infeasible")
        assert out.strip().splitlines()[-1].startswith("feasible: every slot's"), out
        assert "INFEASIBLE" not in out


def test_check_json(capsys):
    code, out, _ = run_cli(capsys, "check", "paper_5_helix", "--json")
    rep = json.loads(out)
    assert code == 0 and rep["feasible"] and rep["rti"]
    f1 = next(a for a in rep["agents"] if a["id"] == "F1")
    # Theorem 2: c2 = min(27 - 24.5, 23.5 - 21) / 0.09
    assert f1["theorem2_c2_m"] == pytest.approx(2.5 / 0.09)
    # the slot 18 m behind and to the left of a 0.08 rad/s turn: |v + omega x p|
    w, p = np.array([-0.008, 0, 0.08]), np.array([-18.0, -18.0, 0.0])
    assert f1["v_required_mps"][0] == pytest.approx(np.linalg.norm(np.array([24.0, 0, 0]) + np.cross(w, p)))


def test_duration_and_seed_overrides(capsys, tmp_path):
    out = tmp_path / "o"
    code, _, _ = run_cli(capsys, "run", write(tmp_path, SMALL), "--out", out, "--no-plots", "--duration", "1", "--seed", "7")
    assert code == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["duration_s"] == 1.0 and s["seed"] == 7
    assert s["backends"]["kinematic"]["rows"] == 51 * 3
    code, _, err = run_cli(capsys, "run", write(tmp_path, SMALL), "--out", out, "--duration", "1.011")
    assert code == 2 and "whole number of steps" in err


def test_unknown_backend_and_unwritable_out(capsys, tmp_path):
    path = write(tmp_path, SMALL)
    code, _, err = run_cli(capsys, "run", path, "--backend", "warp")
    assert code == 2 and err.startswith("error: --backend: unknown backend 'warp'")
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, _, err = run_cli(capsys, "run", path, "--out", blocker / "sub")
    assert code == 2 and err.startswith(f"error: {blocker / 'sub'}: cannot create the output directory")


def test_fault_keeps_rows_and_exits_3(capsys, tmp_path, monkeypatch):
    """A backend that goes NaN mid-run: CSV up to then, summary says what/when/who, exit 3."""
    from fwformation import backends

    Faulty = nan_backend(agent=2, at_step=30)
    monkeypatch.setattr(backends, "get_backend", lambda name, **kw: Faulty())
    out = tmp_path / "o"
    code, _, err = run_cli(capsys, "run", write(tmp_path, SMALL), "--out", out, "--no-plots")
    assert code == 3
    assert "fault" in err and "F2" in err
    s = json.loads((out / "summary.json").read_text())
    kin = s["backends"]["kinematic"]
    assert kin["status"] == "fault" and kin["fault"]["agent"] == "F2"
    assert kin["fault"]["t_s"] == pytest.approx(30 * 0.02)
    _, rows = _read_csv(out / "kinematic.csv")
    assert len(rows) == 30 * 3  # steps 0..29 were recorded, the NaN state was not


def test_console_script_help_is_fast_and_light():
    # the installed entry point; --help must not import numpy, matplotlib or jsbsim
    code = (
        "import sys, runpy; sys.argv=['fwformation','--help']\n"
        "try:\n    import fwformation.cli as c; c.main(['--help'])\nexcept SystemExit: pass\n"
        "print(sorted(m for m in ('numpy','matplotlib','jsbsim') if m in sys.modules))"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env={**os.environ})
    assert res.returncode == 0
    assert res.stdout.strip().splitlines()[-1] == "[]"
    assert "run" in res.stdout and "check" in res.stdout
