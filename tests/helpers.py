"""Small shared helpers for the tests (scenario text, CLI runs in-process)."""

from __future__ import annotations

import textwrap

import numpy as np

from fwformation import cli


def twist_matrix(xi):
    """The 4x4 twist matrix of (omega, v), written out by hand (the tests' independent hat)."""
    X = np.zeros((4, 4))
    w = xi[:3]
    X[:3, :3] = [[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]
    X[:3, 3] = xi[3:]
    return X

# a 3-agent scenario on a climbing helix, short enough for end-to-end tests
SMALL = textwrap.dedent(
    """\
    name: small
    duration: 2.0
    dt: 0.02
    reference:
      v: 20.0
      omega: [-0.01, 0.0, 0.1]
      initial: {position: [0, 0, -100], euler_deg: [0, 0, 0]}
    controller: {kp: 0.8, ka: 1.0}
    limits:
      leader:   {alpha: 0.11, v: [19, 21]}
      follower: {alpha: 0.5, v: [14, 26]}
    agents:
      - {id: L, parents: []}
      - {id: F1, parents: [L], offset: [-15, -15, 0],
         initial_error: {position: [3, -2, 1], euler_deg: [0, 3, -5]}}
      - {id: F2, parents: [L, F1], weights: [0.5], offset: [-10, 10, 0],
         initial_error: {position: [-2, 2, -1]}}
    """
)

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


def write(tmp_path, text, name="s.yaml"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def run_cli(capsys, *argv):
    """Run the CLI in-process; return (exit code, stdout, stderr)."""
    code = cli.main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err
