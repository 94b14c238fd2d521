"""Small shared helpers for the tests (scenario text, CLI runs in-process)."""

from __future__ import annotations

import contextlib
import dataclasses
import sys
from pathlib import Path

import numpy as np
from scipy import linalg

from fwformation import cli

# the scenario texts the tools use too live in tools/_common.py (tools must not import the tests)
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
from _common import SMALL, STURN, chain_text, sturn_text  # noqa: E402,F401  - re-exported for the tests


def twist_matrix(xi):
    """The 4x4 twist matrix of (omega, v), written out by hand (the tests' independent hat)."""
    X = np.zeros((4, 4))
    w = xi[:3]
    X[:3, :3] = [[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]
    X[:3, 3] = xi[3:]
    return X

# three Aerosondes on a climbing helix, for the 6-DOF and MAVLink tests
THREE = """\
name: three
duration: 20.0
dt: 0.02
reference:
  v: 24.0
  omega: [-0.008, 0.0, 0.08]
  initial: {position: [0, 0, -120], euler_deg: [0, 5.7106, 0]}
controller: {kp: 0.5, ka: 0.3}
limits:
  leader:   {alpha: 0.09, v: [23.5, 24.5]}
  follower: {alpha: 0.5, v: [19, 29]}
backend: {fdm_hz: 100, aircraft: aerosonde, inner_loop: path}
agents:
  - {id: L, parents: []}
  - {id: F1, parents: [L], offset: [-18, -18, 0], initial_error: {position: [4, -3, 2]}}
  - {id: F2, parents: [L], offset: [-18, 18, 0], initial_error: {position: [-3, 4, -2]}}
"""






# two- and three-parent nodes, a rolled slot (the parents of K differ by 0.5 rad: the closed-form branch of
# the SE(3) log/exp), an identity slot on the rotation axis, a 3-D rotating reference
MIXED = """\
name: mixed
duration: 10.0
dt: 0.01
reference:
  v: "24 + 0.5*sin(0.4*t)"
  omega: ["0.02*cos(0.3*t)", "0.01*sin(0.7*t)", "0.06*sin(0.25*t) + 0.01"]
  initial: {position: [0, 0, -150], euler_deg: [0, 0, 0]}
controller: {kp: 0.5, ka: 0.3}
agents:
  - {id: L, parents: []}
  - {id: A, parents: [L], offset: [-12, -9, 2]}
  - {id: B, parents: [L], offset: [-12, 9, -1], phi_deg: 30}
  - {id: K, parents: [A, B], weights: [0.3], offset: [-10, 0, 1]}
  - {id: T, parents: [A, K, B], weights: [0.5, 0.4], offset: [-8, 3, 0]}
  - {id: Z, parents: [K], offset: [0, 0, 5], attitude: identity}
  - {id: Y, parents: [T], offset: [-9, -4, 0]}
"""


TOOLS = Path(__file__).resolve().parents[1] / "tools"


def run_tool(name, *argv, timeout=600):
    """Run ``tools/NAME`` in a fresh interpreter; its stdout (the test fails with its stderr if it exits non-zero)."""
    import subprocess

    r = subprocess.run([sys.executable, str(TOOLS / name), *[str(a) for a in argv]], capture_output=True, text=True,
                       timeout=timeout)
    assert r.returncode == 0, r.stderr[-2000:]
    return r.stdout


def timed_rows(stdout, rows, hi):
    """The number after each row label of ``rows`` in a tool's output, each checked to be in (0, hi)."""
    out = {}
    for row in rows:
        line = next(ln for ln in stdout.splitlines() if ln.strip().startswith(row))
        out[row] = float(line.strip()[len(row):].split()[0])
        assert 0 < out[row] < hi, line
    return out


def in_formation(scn):
    return dataclasses.replace(scn, agents=tuple(
        dataclasses.replace(a, initial_position_error_m=(0, 0, 0), initial_attitude_error_rad=(0, 0, 0)) for a in scn.agents))


def write(tmp_path, text, name="s.yaml"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def run_cli(capsys, *argv):
    """Run the CLI in-process; return (exit code, stdout, stderr)."""
    code = cli.main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


# ---- the sensors tests' scenario and the filter's steady state (an independent derivation)


def straight(duration, dt, offsets, sensors, kp=0.8, ka=0.5):
    return {
        "duration": duration, "dt": dt, "seed": 4,
        "reference": {"v": 20.0, "omega": [0, 0, 0], "initial": {"position": [0, 0, -100]}},
        "controller": {"kp": kp, "ka": ka},
        "limits": {"leader": {"alpha": 1.0, "v": [10, 30]}, "follower": {"alpha": 2.0, "v": [5, 40]}},
        "agents": [{"id": "L", "parents": []}]
        + [{"id": f"F{i + 1}", "parents": ["L"], "offset": list(o)} for i, o in enumerate(offsets)],
        "sensors": sensors,
    }


def axis_model(dt, q):
    """Per NED axis: the error's one-step transition F and process noise Q1 (e_v += n, e_p += dt e_v)."""
    F = np.array([[1.0, dt], [0.0, 1.0]])
    G = np.array([[dt], [1.0]])
    return F, q * dt * (G @ G.T)


def steady_filter(dt, m, q, sp, sv):
    """The filter's steady state at its fixes (every m steps): prior and posterior covariance, gain."""
    F, Q1 = axis_model(dt, q)
    Fm = np.linalg.matrix_power(F, m)
    Qm = sum(np.linalg.matrix_power(F, j) @ Q1 @ np.linalg.matrix_power(F, j).T for j in range(m))
    R = np.diag([sp ** 2, sv ** 2])
    P_prior = linalg.solve_discrete_are(Fm.T, np.eye(2), Qm, R)
    K = P_prior @ np.linalg.inv(P_prior + R)
    return P_prior, (np.eye(2) - K) @ P_prior, K


@contextlib.contextmanager
def lane_spy():
    """Note, for every ``simulate`` call inside the block, whether it took the fast lane.

    Wraps ``fwformation.sim.loop._lane_of`` (restored on exit); yields the list that gets one bool
    per call (True: the backend returned a lane runner).
    """
    from fwformation.sim import loop

    taken = []
    orig = loop._lane_of

    def spy(backend, ctrl, state):
        runner = orig(backend, ctrl, state)
        taken.append(runner is not None)
        return runner

    loop._lane_of = spy
    try:
        yield taken
    finally:
        loop._lane_of = orig


def nan_backend(agent: int = 2, at_step: int = 30):
    """A kinematic backend class whose ``step`` number ``at_step`` returns a NaN in agent ``agent``'s
    north position (the state check then ends the run with a fault at that step)."""
    from fwformation.backends.kinematic import KinematicBackend

    class NanAt(KinematicBackend):
        name = "kinematic"

        def step(self, commands):
            st = super().step(commands)
            self.k = getattr(self, "k", 0) + 1
            if self.k == at_step:
                st.g[agent, 0, 3] = np.nan
            return st

    return NanAt
