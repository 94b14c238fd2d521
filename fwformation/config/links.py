"""Links on the DAG's edges: what a follower knows of its parents, and when.

Without a ``links:`` section every follower reads its parents' states of the
same instant, as the paper assumes. With one, each edge of the DAG (parent ->
follower) is a radio link of its own, carrying the parent's broadcast state.

The message
-----------
What crosses a link is the parent's *formation state message*, a compact
message of our own (not a MAVLink one): the parent's controlled frame as it
knows it (its own estimate, see :mod:`fwformation.config.sensors`), its body twist
and a time stamp::

    uint32  time_boot_ms         time stamp of the state (the sender's clock; clocks are synchronised)
    uint8   sender id            the DAG agent
    float32 x, y, z              position, NED about the shared origin, m
    float32 q[4]                 attitude quaternion (body FRD -> NED)
    float32 wx, wy, wz           body angular velocity, rad/s
    float32 vx                   forward speed, m/s (v_y = v_z = 0: the kinematic frame is nonholonomic)
    ---------------------------  4 + 1 + 12 + 16 + 12 + 4 = 49 bytes of payload

(:data:`MESSAGE_PAYLOAD_BYTES`; MAVLink 2 framing would add 12 to 25 bytes).
The same content spread over standard MAVLink messages would be
``GLOBAL_POSITION_INT`` (28 bytes: position and NED velocity) plus
``ATTITUDE_QUATERNION`` (32 bytes: attitude and body rates), 60 bytes of
payload in two frames. The simulation carries the numbers in float64: the
float32 rounding (0.1 mm at 1 km) is far below any effect studied here.

The link model
--------------
Per edge, with the scenario-wide values overridden per edge (``links.edges``):

* **rate** ``rate_hz``: the parent sends message ``j`` at ``t = j / rate_hz``,
  that is at the first control step ``t_s >= j / rate_hz``, carrying its state
  at ``t_s`` (at most one message per control step; default: every step);
* **delay** ``latency_s + U[0, jitter_s]`` (uniform, drawn per message); the
  message is delivered at the first control step at or after ``t_s + delay``
  ("to the step"); with jitter, messages can overtake each other, and the
  follower keeps the newest by time stamp;
* **loss**: a Gilbert-Elliott channel, per message: first the channel's state
  moves (good -> bad with probability ``burst_loss.p_enter``, bad -> good with
  ``p_exit``), then a message in the bad state is lost, one in the good state
  with probability ``loss``. Bursts of the bad state last ``1 / p_exit``
  messages on average; the long-run loss rate is
  ``pi_g loss + pi_b``, ``pi_b = p_enter / (p_enter + p_exit)``;
* **outages** ``[[start_s, end_s], ...]``: every message sent in
  ``[start_s, end_s)`` is lost (a link that drops and comes back).

At ``t = 0`` every follower knows its parents' initial states (the formation
exchanged them before the start). Randomness: one numpy Generator seeded
with ``(scenario seed, 1101)`` draws a table of uniforms indexed (message,
edge, use): each edge has its own stream of draws, which does not change when
another edge's settings do.

The follower's view of a parent
-------------------------------
From the newest message it has received, sent at ``t_s`` with state
``(g_s, xi_s)``, a follower predicts the parent now by the exact SE(3)
exponential along the message's twist, ``g_s exp((t - t_s) xi_s)`` (exact for
a parent flying a constant twist), and feeds forward ``xi_s``; the data age
``t - t_s`` is recorded. When any of its parents' data is older than
``timeout_s`` the follower flies its *fallback* instead of the formation law:

* ``hold`` (default): it keeps flying the last command it computed before the
  timeout (a constant twist: on a formation flying a constant twist this is
  the slot's own motion, so it stays near its slot);
* ``level``: wings level, straight, at the last commanded speed: the angular
  rate ``-k_p log(R_z(psi)^T R)^vee`` takes roll and pitch to zero (within the
  agent's angular-rate limit) and holds the heading.

It returns to the formation law as soon as every parent's data is fresh again.
The schedule of deliveries does not depend on the flight, so it is drawn
before the run (:func:`link_schedule`); the loop only looks it up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numba import njit

from fwformation import _kernel_cache  # noqa: F401  - before any @njit: one cache stamp for every kernel file

__all__ = [
    "MESSAGE_PAYLOAD_BYTES",
    "LinkParams",
    "LinksSpec",
    "LinkSchedule",
    "edge_table",
    "parse_links",
    "link_schedule",
    "LINK_STREAM",
]

#: the formation state message's payload (see the module docstring)
MESSAGE_PAYLOAD_BYTES = 4 + 1 + 12 + 16 + 12 + 4
#: the second word of the links' seed sequence (the first is the scenario seed)
LINK_STREAM = 1101
FALLBACKS = ("hold", "level")
#: the longest latency or jitter of a link (s): a message an hour late is no formation link
MAX_DELAY_S = 3600.0
_EDGE_KEYS = ("rate_hz", "latency_s", "jitter_s", "loss", "burst_loss", "outages")
LINK_KEYS = _EDGE_KEYS + ("timeout_s", "fallback", "edges")


@dataclass(frozen=True)
class LinkParams:
    """One link's model (see the module docstring); SI units.

    Attributes
    ----------
    rate_hz : float or None
        Messages per second; None: one every control step.
    latency_s, jitter_s : float
        The delay is ``latency_s + U[0, jitter_s]``.
    loss : float
        Loss probability of a message in the channel's good state.
    p_enter, p_exit : float
        Gilbert-Elliott transition probabilities per message (good -> bad, bad -> good).
    outages_s : tuple of (start, end)
        Intervals (s) in which every message sent is lost.
    """

    rate_hz: float | None = None
    latency_s: float = 0.0
    jitter_s: float = 0.0
    loss: float = 0.0
    p_enter: float = 0.0
    p_exit: float = 1.0
    outages_s: tuple = ()

    def period_s(self, dt_s: float) -> float:
        """The time between two messages (s): ``1 / rate_hz``, or ``dt_s``."""
        return dt_s if self.rate_hz is None else 1.0 / self.rate_hz


@dataclass(frozen=True)
class LinksSpec:
    """The ``links:`` section: one :class:`LinkParams` per DAG edge, the timeout and the fallback.

    Attributes
    ----------
    edges : tuple of LinkParams
        In the order of :func:`edge_table` (agent by agent, parents in their listed order).
    timeout_s : float
        Data older than this puts the follower in its fallback.
    fallback : {"hold", "level"}
    default : LinkParams
        The scenario-wide values (before the per-edge overrides).
    """

    edges: tuple
    timeout_s: float = 1.0
    fallback: str = "hold"
    default: LinkParams = field(default_factory=LinkParams)


def edge_table(dag) -> tuple[np.ndarray, np.ndarray]:
    """The DAG's edges in their fixed order: ``(edges (E, 3) [follower, parent, position in the
    follower's parent list], eoff (N,) the index of each agent's first edge, -1 for the root)``."""
    rows, eoff = [], np.full(dag.n, -1, dtype=np.int64)
    for k in range(dag.n):
        if dag.parents[k]:
            eoff[k] = len(rows)
        for j, p in enumerate(dag.parents[k]):
            rows.append((k, p, j))
    return np.array(rows, dtype=np.int64).reshape(len(rows), 3), eoff


# ---------------------------------------------------------------- parsing
def _params(v, node, path, base: LinkParams, dt: float, line=None) -> LinkParams:
    """The link keys of ``node`` over ``base`` (``v`` is scenario.py's validator)."""
    out = base
    if "rate_hz" in node:
        r = v.number(node, "rate_hz", f"{path}.rate_hz", positive=True)
        if r > 1.0 / dt * (1 + 1e-9):
            v.fail(f"{path}.rate_hz", f"must be at most one message per control step (1/dt = {1.0 / dt:g} Hz), got {r:g}",
                   v.line_of(node, "rate_hz"))
        out = replace(out, rate_hz=r)
    for key in ("latency_s", "jitter_s"):  # the delivery ring holds that much of every agent's state
        if key in node:
            out = replace(out, **{key: v.number(node, key, f"{path}.{key}", nonneg=True, hi=MAX_DELAY_S)})
    if "loss" in node:
        out = replace(out, loss=v.number(node, "loss", f"{path}.loss", lo=0.0, hi=1.0))
    if "burst_loss" in node:
        b = v.mapping(node["burst_loss"], f"{path}.burst_loss", ("p_enter", "p_exit"), ("p_enter", "p_exit"),
                      v.line_of(node, "burst_loss"))
        pe = v.number(b, "p_enter", f"{path}.burst_loss.p_enter", lo=0.0, hi=1.0)
        px = v.number(b, "p_exit", f"{path}.burst_loss.p_exit", lo=0.0, hi=1.0)
        if pe > 0 and px <= 0:
            v.fail(f"{path}.burst_loss.p_exit", "must be positive (a burst that never ends is a dead link: use outages)",
                   v.line_of(b, "p_exit"))
        out = replace(out, p_enter=pe, p_exit=px)
    if "outages" in node:
        seq = node["outages"]
        line = v.line_of(node, "outages")
        if not isinstance(seq, list):
            v.fail(f"{path}.outages", "must be a list of [start_s, end_s] intervals", line)
        ivs = []
        for i, iv in enumerate(seq):
            ok = isinstance(iv, list) and len(iv) == 2 and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in iv)
            if not ok:
                v.fail(f"{path}.outages[{i}]", "must be [start_s, end_s], two numbers", v.line_of(seq, i))
            a, b = float(iv[0]), float(iv[1])
            if not (0.0 <= a < b):
                v.fail(f"{path}.outages[{i}]", f"must be [start_s, end_s] with 0 <= start_s < end_s, got [{a:g}, {b:g}]",
                       v.line_of(seq, i))
            ivs.append((a, b))
        out = replace(out, outages_s=tuple(ivs))
    return out


def parse_links(v, node, dag, dt: float, line=None) -> LinksSpec:
    """Validate the ``links:`` section against the DAG (``v``: :mod:`fwformation.scenario`'s validator).

    Raises
    ------
    ScenarioError
        Through ``v``: unknown keys, values out of range, an edge that is not
        in the DAG or given twice, a timeout no healthy link can meet.
    """
    v.mapping(node, "links", LINK_KEYS, (), line)
    base = _params(v, node, "links", LinkParams(), dt, line)
    timeout = v.number(node, "timeout_s", "links.timeout_s", positive=True, default=1.0)
    fallback = v.choice(node, "fallback", "links.fallback", FALLBACKS, "hold")
    edges, _ = edge_table(dag)
    params = [base] * len(edges)
    index = {(int(p), int(k)): e for e, (k, p, _j) in enumerate(edges)}
    if "edges" in node:
        seq = node["edges"]
        if not isinstance(seq, list):
            v.fail("links.edges", "must be a list of {from: PARENT, to: FOLLOWER, ...} overrides", v.line_of(node, "edges"))
        seen = {}
        for i, item in enumerate(seq):
            path = f"links.edges[{i}]"
            v.mapping(item, path, ("from", "to") + _EDGE_KEYS, ("from", "to"), v.line_of(seq, i))
            ends = []
            for key in ("from", "to"):
                name = str(item[key])
                if name not in dag.ids:
                    v.fail(f"{path}.{key}", f"unknown agent {name!r}", v.line_of(item, key))
                ends.append(dag.index(name))
            p, k = ends
            if (p, k) not in index:
                have = ", ".join(dag.ids[q] for q in dag.parents[k]) or "none: it is the root"
                v.fail(path, f"{dag.ids[p]} -> {dag.ids[k]} is not an edge of the DAG ({dag.ids[k]}'s parents: {have})",
                       v.line_of(seq, i))
            if (p, k) in seen:
                v.fail(path, f"the edge {dag.ids[p]} -> {dag.ids[k]} is given twice (also links.edges[{seen[p, k]}])",
                       v.line_of(seq, i))
            seen[p, k] = i
            params[index[p, k]] = _params(v, item, path, base, dt)
    for e, prm in enumerate(params):
        oldest = prm.latency_s + prm.jitter_s + prm.period_s(dt)
        if timeout < oldest - 1e-12:
            k, p = int(edges[e, 0]), int(edges[e, 1])
            v.fail("links.timeout_s", f"{timeout:g} s is shorter than the oldest data the healthy link "
                   f"{dag.ids[p]} -> {dag.ids[k]} delivers (latency + jitter + 1/rate = {oldest:g} s): "
                   "the follower would never leave its fallback", v.line_of(node, "timeout_s"))
    return LinksSpec(tuple(params), timeout, fallback, base)


# ---------------------------------------------------------------- schedule
@dataclass
class LinkSchedule:
    """Every edge's messages and what each follower holds at every control step.

    Attributes
    ----------
    edges : array (E, 3) int
        ``[follower, parent, position in the follower's parent list]`` (:func:`edge_table`).
    eoff : array (N,) int
        Each agent's first edge (-1 for the root).
    recv : array (K + 1, E) int
        The send step of the newest message edge ``e`` has received by step ``k`` (a view of
        ``table``'s first E columns).
    table : array (K + 1, E + 1) int
        What the loop's kernels read: ``recv``, and in column E 1 at the steps some edge sends a
        message (the only steps whose broadcasts a view can ever use), else 0.
    down : array (K + 1, N) bool
        The agent flies its fallback at step ``k`` (some parent's data older than the timeout).
    msg_off : array (E + 1,) int
        Edge ``e``'s messages are ``msg_send[msg_off[e]:msg_off[e + 1]]``.
    msg_send, msg_arrive : array (M,) int
        Send step, and delivery step (-1: lost) of every message; a delivery
        after the last step is still recorded as delivered.
    history : int
        How many steps back a message can be when it is first used (the loop's ring length).
    dt_s, timeout_s : float
    """

    edges: np.ndarray
    eoff: np.ndarray
    recv: np.ndarray
    down: np.ndarray
    msg_off: np.ndarray
    msg_send: np.ndarray
    msg_arrive: np.ndarray
    history: int
    dt_s: float
    timeout_s: float
    table: np.ndarray | None = None

    def age_s(self, rows: int | None = None) -> np.ndarray:
        """(T, E) data age of every edge at every step, s."""
        r = self.recv if rows is None else self.recv[:rows]
        k = np.arange(r.shape[0])[:, None]
        return (k - r) * self.dt_s

    def edge_stats(self, rows: int | None = None) -> list:
        """Per edge: messages sent up to ``rows`` steps, lost, measured loss rate, mean and max age."""
        rows = self.recv.shape[0] if rows is None else rows
        age = self.age_s(rows)
        out = []
        for e in range(len(self.edges)):
            s = self.msg_send[self.msg_off[e]:self.msg_off[e + 1]]
            a = self.msg_arrive[self.msg_off[e]:self.msg_off[e + 1]]
            sent = s < rows
            n, lost = int(sent.sum()), int((a[sent] < 0).sum())
            out.append({"sent": n, "lost": lost, "loss_measured": lost / n if n else None,
                        "age_mean_s": float(age[:, e].mean()) if rows else None,
                        "age_max_s": float(age[:, e].max()) if rows else None})
        return out


def _n_messages(rate_hz, dt: float, K: int) -> int:
    """How many messages a link of ``rate_hz`` (None: every step) sends over steps 0..K."""
    if rate_hz is None:
        return K + 1
    per = 1.0 / (rate_hz * dt)  # control steps per message, >= 1
    return int(math.floor(K / per + 1e-6)) + 1


def link_schedule(spec: LinksSpec, dag, dt: float, n_steps: int, seed: int) -> LinkSchedule:
    """Draw every message's fate and tabulate what each follower holds at each step.

    Parameters
    ----------
    spec : LinksSpec
    dag : Dag
    dt : float
        The control step, s.
    n_steps : int
        K: the run has steps 0..K.
    seed : int
        The scenario's seed.

    Returns
    -------
    LinkSchedule
    """
    edges, eoff = edge_table(dag)
    E, K = len(edges), int(n_steps)
    counts = np.array([_n_messages(p.rate_hz, dt, K) for p in spec.edges], dtype=np.int64)
    n_max = int(counts.max()) if E else 0
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(seed), LINK_STREAM])))
    u = rng.random((n_max, E, 3))  # [message j, edge e, (channel state, loss, jitter)]
    prm = np.array([[0.0 if p.rate_hz is None else p.rate_hz, p.latency_s, p.jitter_s, p.loss, p.p_enter, p.p_exit]
                    for p in spec.edges], dtype=np.float64).reshape(E, 6)
    out_off = np.zeros(E + 1, dtype=np.int64)
    out_off[1:] = np.cumsum([len(p.outages_s) for p in spec.edges])
    outages = np.array([iv for p in spec.edges for iv in p.outages_s], dtype=np.float64).reshape(-1, 2)
    msg_off = np.zeros(E + 1, dtype=np.int64)
    msg_off[1:] = np.cumsum(counts)
    msg_send = np.zeros(int(msg_off[-1]), dtype=np.int64)
    msg_arr = np.zeros(int(msg_off[-1]), dtype=np.int64)
    recv_t = np.empty((E, K + 1), dtype=np.int64)  # per edge contiguous, then one blocked transpose
    history = _schedule(prm, out_off, outages, u, float(dt), K, msg_off, msg_send, msg_arr, recv_t)
    table = np.empty((K + 1, E + 1), dtype=np.int64)  # the loop reads one row per step
    table[:, :E] = recv_t.T
    table[:, E] = 0
    table[msg_send[msg_send <= K], E] = 1  # the steps some edge sends at (step 0 always: every edge's first message)
    table[0, E] = 1
    recv = table[:, :E]
    down = np.zeros((K + 1, dag.n), dtype=np.bool_)
    _down(table, edges, float(dt), float(spec.timeout_s) + 1e-9, down)
    return LinkSchedule(edges, eoff, recv, down, msg_off, msg_send, msg_arr, int(history), float(dt),
                        float(spec.timeout_s), table)


@njit(cache=True, error_model="numpy")
def _down(table, edges, dt, limit_s, down):
    """``down[k, f]``: some parent's data older than ``limit_s`` at step ``k`` (``(k - recv) dt``)."""
    E = edges.shape[0]
    for k in range(table.shape[0]):
        for e in range(E):
            if (k - table[k, e]) * dt > limit_s:
                down[k, edges[e, 0]] = True


@njit(cache=True, error_model="numpy")
def _schedule(prm, out_off, outages, u, dt, K, msg_off, msg_send, msg_arr, recv_t):
    """Every edge's messages (send step, delivery step or -1) and the newest received send step at
    every step (``recv_t`` (E, K + 1)); returns the longest delay in steps + 2 (the loop's ring length)."""
    E = prm.shape[0]
    history = 1
    best = np.empty(K + 1, dtype=np.int64)
    for e in range(E):
        rate, lat, jit, loss, p_enter, p_exit = prm[e, 0], prm[e, 1], prm[e, 2], prm[e, 3], prm[e, 4], prm[e, 5]
        per = 1.0 if rate == 0.0 else 1.0 / (rate * dt)
        for k in range(K + 1):
            best[k] = -1
        best[0] = 0  # the initial states are known to everyone
        bad = False
        o = msg_off[e]
        for j in range(msg_off[e + 1] - o):
            s = j if rate == 0.0 else int(math.ceil(j * per - 1e-6))
            msg_send[o + j] = s
            lost = False
            if p_enter > 0.0:  # Gilbert-Elliott: the channel moves first, then the message meets it
                bad = (u[j, e, 0] >= p_exit) if bad else (u[j, e, 0] < p_enter)
                lost = bad
            if loss > 0.0 and u[j, e, 1] < loss:
                lost = True
            t_s = s * dt
            for q in range(out_off[e], out_off[e + 1]):
                if t_s >= outages[q, 0] - 1e-9 and t_s < outages[q, 1] - 1e-9:
                    lost = True
            if lost:
                msg_arr[o + j] = -1
                continue
            a = s + int(math.ceil((lat + jit * u[j, e, 2]) / dt - 1e-6))
            msg_arr[o + j] = a
            history = max(history, a - s + 2)
            if a <= K and s > best[a]:
                best[a] = s
        newest = -1
        for k in range(K + 1):
            if best[k] > newest:
                newest = best[k]
            recv_t[e, k] = newest
    return history
