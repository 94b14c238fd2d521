"""Scenario texts the tools and the tests share (one home; ``tests/helpers.py`` re-exports them).

Here, not in the package: they are fixtures for checks and reports, not something a user of
fwformation loads, and ``tools/`` must not depend on ``tests/`` (the tests may import from here:
``tests/helpers.py`` puts this folder on ``sys.path``). Nothing here imports fwformation.

* :data:`SMALL`: three agents on a climbing helix, 2 s at dt 0.02 (end-to-end runs in seconds);
* :func:`sturn_text`: the S-turn of issue 12 (a time-varying reference), a chain of six levels
  with one two-parent node; :data:`STURN` is its 20 s form without initial errors;
* :func:`chain_text`: the S-turn's reference flown by a chain of followers.
"""

from __future__ import annotations

import textwrap

__all__ = ["SMALL", "STURN", "sturn_text", "chain_text"]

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

# the S-turn's agents: (id, parents and weights, offset, initial position error in m)
_STURN_AGENTS = (
    ("A", "[L]", "[-10, -10, 0]", "[2, -1, 1]"),
    ("B", "[A]", "[-10, 10, 0]", "[-1, 2, -1]"),
    ("C", "[B]", "[-10, -10, 0]", "[1, 1, 1]"),
    ("D", "[C, B], weights: [0.5]", "[-10, 10, 0]", "[-1, -1, 1]"),
    ("E", "[D]", "[-10, -10, 0]", "[1, -2, 0]"),
    ("F", "[E]", "[-10, 10, 0]", "[2, 1, -1]"),
)


def sturn_text(duration: float = 20.0, initial_errors: bool = False) -> str:
    """The S-turn scenario of issue 12 as YAML text.

    Parameters
    ----------
    duration : float
        Simulated time, s (written as given: ``20.0`` gives ``duration: 20.0``).
    initial_errors : bool
        Start the followers 1.4-2.4 m off their slots (else in formation).

    Returns
    -------
    str
        L, then A..F a chain of six levels (D with two parents, C and B), v 25 m/s, dt 0.01 s,
        pitch and yaw rates ``0.004 sin(2 pi t / 37)`` and ``0.04 sin(2 pi t / 53)`` rad/s.
    """
    agents = ["  - {id: L, parents: []}"]
    for aid, parents, offset, err in _STURN_AGENTS:
        tail = f", initial_error: {{position: {err}}}" if initial_errors else ""
        agents.append(f"  - {{id: {aid}, parents: {parents}, offset: {offset}{tail}}}")
    return f"""\
name: s-turn
duration: {duration}
dt: 0.01
reference:
  v: 25.0
  omega: [0, "0.004*sin(2*pi*t/37)", "0.04*sin(2*pi*t/53)"]
  initial: {{position: [0, 0, -150], euler_deg: [0, 0, 0]}}
controller: {{kp: 0.5, ka: 0.3}}
limits:
  leader:   {{alpha: 0.1, v: [24, 26]}}
  follower: {{alpha: 1.0, v: [10, 40]}}
agents:
""" + "\n".join(agents) + "\n"


STURN = sturn_text()


def chain_text(levels: int = 12, duration: float = 20.0, name: str = "s-turn", first_error: bool = False) -> str:
    """The S-turn's reference flown by a chain ``A0 <- A1 <- ... <- A{levels}`` (offsets alternating sides).

    Parameters
    ----------
    levels : int
        Followers in the chain.
    duration : float
        Simulated time, s.
    name : str
        The scenario's name.
    first_error : bool
        Start A1 1.5 m off its slot (the others in formation).

    Returns
    -------
    str
        The scenario as YAML text, the followers' limits widened (alpha 2, v 5..60 m/s).
    """
    agents = ["  - {id: A0, parents: []}"]
    for i in range(1, levels + 1):
        err = ", initial_error: {position: [1, -1, 0.5]}" if first_error and i == 1 else ""
        agents.append(f"  - {{id: A{i}, parents: [A{i - 1}], offset: [-10, {-6 if i % 2 else 6}, 0]{err}}}")
    head = sturn_text(duration).split("agents:")[0].replace("name: s-turn", f"name: {name}").replace(
        "follower: {alpha: 1.0, v: [10, 40]}", "follower: {alpha: 2.0, v: [5, 60]}")
    return head + "agents:\n" + "\n".join(agents) + "\n"
