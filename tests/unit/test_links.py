"""Links on the DAG's edges (fwformation/config/links.py, fwformation/sim/knowledge.py): the model.

The delivery schedule against the model's arithmetic, loss rates and
Gilbert-Elliott burst lengths against the Markov chain's closed forms (3
sigma), every edge's own random stream, the follower's view of a parent
against the kinematic integration of a constant twist, bad input.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from fwformation.config.links import LinkParams, LinksSpec, link_schedule
from fwformation.config.scenario import bundled_dir, parse_scenario
from fwformation.formation.topology import build_dag
from fwformation.geometry.lie import se3_exp
from fwformation.sim.knowledge import Knowledge, know_after, know_before

from helpers import run_cli, write

CHAIN = build_dag(["L", "F1", "F2"], [[], ["L"], ["L", "F1"]])


def _spec(p: LinkParams, n_edges=3, timeout=1.0, fallback="hold"):
    return LinksSpec((p,) * n_edges, timeout, fallback, p)


def _helix(**extra):
    raw = yaml.safe_load((bundled_dir("scenarios") / "paper_5_helix.yaml").read_text())
    raw.update(extra)
    return raw


@pytest.mark.parametrize("rate_hz, latency_s", [(20.0, 0.05), (30.0, 0.033), (None, 0.2), (7.0, 0.0)])
def test_latency_without_loss_delivers_every_message_latency_later_at_the_rate(rate_hz, latency_s):
    dt, K = 0.01, 3000
    sch = link_schedule(_spec(LinkParams(rate_hz=rate_hz, latency_s=latency_s)), CHAIN, dt, K, seed=3)
    for e in range(3):
        s = sch.msg_send[sch.msg_off[e]:sch.msg_off[e + 1]]
        a = sch.msg_arrive[sch.msg_off[e]:sch.msg_off[e + 1]]
        # sent at the first step at or after j / rate: one message per period
        per = 1.0 if rate_hz is None else 1.0 / (rate_hz * dt)
        j = np.arange(len(s))
        assert np.array_equal(s, np.ceil(j * per - 1e-9).astype(int))
        assert len(s) == math.floor(K / per + 1e-9) + 1
        # every one delivered, at the first step at or after t_s + latency ("to the step")
        assert np.all(a >= 0)
        assert np.array_equal(a - s, np.full(len(s), math.ceil(latency_s / dt - 1e-9)))
        # what the follower holds: the newest message delivered, so the age is latency .. latency + period
        d = math.ceil(latency_s / dt - 1e-9)
        ks = np.arange(d, K + 1)
        newest = s[np.searchsorted(a, ks, side="right") - 1]
        assert np.array_equal(sch.recv[d:, e], newest)
    assert not sch.down.any()


def test_a_long_run_loses_the_configured_fraction_within_3_sigma():
    p = 0.12
    sch = link_schedule(_spec(LinkParams(loss=p)), CHAIN, 0.01, 60000, seed=11)
    for st in sch.edge_stats():
        n = st["sent"]
        assert abs(st["loss_measured"] - p) < 3 * math.sqrt(p * (1 - p) / n), st


def test_gilbert_elliott_bursts_have_the_model_mean_length_and_loss_rate():
    pe, px = 0.02, 0.25
    K = 200000
    sch = link_schedule(_spec(LinkParams(p_enter=pe, p_exit=px), n_edges=1), build_dag(["L", "F"], [[], ["L"]]),
                        0.01, K, seed=5)
    lost = sch.msg_arrive < 0
    # runs of lost messages are the bad state's sojourns: geometric, mean 1 / p_exit
    edges = np.flatnonzero(np.diff(np.concatenate([[0], lost.astype(int), [0]])))
    runs = edges[1::2] - edges[0::2]
    mean, sd = 1 / px, math.sqrt(1 - px) / px
    assert abs(runs.mean() - mean) < 3 * sd / math.sqrt(len(runs)), (runs.mean(), mean, len(runs))
    # the long-run loss rate pi_b = pe / (pe + px); the chain's correlation widens its spread:
    # var of the mean of n indicators ~ pi_b pi_g (1 + rho) / (1 - rho) / n, rho = 1 - pe - px
    pi_b = pe / (pe + px)
    rho = 1 - pe - px
    sig = math.sqrt(pi_b * (1 - pi_b) * (1 + rho) / (1 - rho) / len(lost))
    assert abs(lost.mean() - pi_b) < 3 * sig, (lost.mean(), pi_b, sig)


def test_outages_lose_what_is_sent_in_them_and_set_the_fallback_after_the_timeout():
    dt = 0.01
    sch = link_schedule(_spec(LinkParams(rate_hz=50, latency_s=0.02, outages_s=((2.0, 5.0),)), n_edges=1,
                              timeout=0.5), build_dag(["L", "F"], [[], ["L"]]), dt, 1000, seed=0)
    s, a = sch.msg_send, sch.msg_arrive
    t = s * dt
    assert np.all(a[(t >= 2.0 - 1e-9) & (t < 5.0 - 1e-9)] < 0)
    assert np.all(a[(t < 2.0 - 1e-9) | (t >= 5.0 - 1e-9)] >= 0)
    age = sch.age_s()[:, 0]
    # the last message before the outage was sent at 1.98 s; the first after it, at 5.00 s, arrives at 5.02 s
    assert age[int(round(5.01 / dt))] == pytest.approx(5.01 - 1.98)
    assert age[int(round(5.02 / dt))] == pytest.approx(0.02)
    down = sch.down[:, 1]
    ks = np.arange(len(down))
    assert np.array_equal(down, age > 0.5 + 1e-9)
    assert down[(ks * dt > 2.49) & (ks * dt < 5.01)].all() and not down[ks * dt >= 5.02 - 1e-9].any()


def test_every_edge_has_its_own_stream_of_draws():
    """Changing one edge's settings leaves the other edges' messages as they were."""
    base = LinkParams(rate_hz=20, latency_s=0.05, jitter_s=0.05, loss=0.2)
    a = link_schedule(LinksSpec((base, base, base), 1.0), CHAIN, 0.01, 2000, seed=1)
    b = link_schedule(LinksSpec((base, LinkParams(rate_hz=50, loss=0.5), base), 1.0), CHAIN, 0.01, 2000, seed=1)
    for e in (0, 2):
        sl = slice(a.msg_off[e], a.msg_off[e + 1])
        sl2 = slice(b.msg_off[e], b.msg_off[e + 1])
        assert np.array_equal(a.msg_arrive[sl], b.msg_arrive[sl2])
    c = link_schedule(LinksSpec((base, base, base), 1.0), CHAIN, 0.01, 2000, seed=2)
    assert not np.array_equal(a.msg_arrive, c.msg_arrive)


def test_jitter_can_reorder_messages_and_the_follower_keeps_the_newest():
    sch = link_schedule(_spec(LinkParams(latency_s=0.0, jitter_s=0.2), n_edges=1), build_dag(["L", "F"], [[], ["L"]]),
                        0.01, 4000, seed=9)
    s, a = sch.msg_send, sch.msg_arrive
    assert np.any(np.diff(a) < 0)  # some overtaking happened
    for k in range(0, 4001, 37):  # newest send step among those delivered by k (the first state is known)
        newest = max([0] + list(s[(a >= 0) & (a <= k)]))
        assert sch.recv[k, 0] == newest
    assert np.all(np.diff(sch.recv[:, 0]) >= 0)


def test_the_view_of_a_parent_on_a_constant_twist_is_its_kinematic_integration():
    """A parent flying a constant twist, seen through a 0.37 s, 5 Hz link: the view the
    follower's controller gets equals the parent's true configuration (kinematic integration)."""
    raw = {
        "duration": 6.0, "dt": 0.01,
        "reference": {"v": 22.0, "omega": [0.02, -0.03, 0.11], "initial": {"position": [0, 0, -100]}},
        "agents": [{"id": "L", "parents": []}, {"id": "F", "parents": ["L"], "offset": [-10, 5, 0]}],
        "links": {"rate_hz": 5, "latency_s": 0.37, "timeout_s": 2.0},
    }
    scn = parse_scenario(raw, "t")
    kn = Knowledge(scn)
    kt = kn.arrays()
    xi = np.array([0.02, -0.03, 0.11, 22.0, 0.0, 0.0])
    step = se3_exp(0.01 * xi)
    g = np.stack([np.eye(4), np.eye(4)])
    g[0, :3, 3] = (0, 0, -100)
    g[1, :3, 3] = (-10, 5, -100)
    src = np.tile(xi, (2, 1))
    worst = 0.0
    ages = set()
    for k in range(scn.n_steps + 1):
        gs = know_before(k, kt, g)
        pv = kt[7]
        if pv[0, 18] == 0.0:  # not the live state: the propagated message
            view = np.eye(4)
            view[:3, :3] = pv[0, :9].reshape(3, 3)
            view[:3, 3] = pv[0, 9:12]
            worst = max(worst, np.abs(view - g[0]).max())
            if k >= 37:  # before the first delivery the view is the initial state carried forward
                ages.add(k - int(kt[2][k, 0]))
            assert np.array_equal(pv[0, 12:18], xi)
        know_after(k, kt, g, gs, g[:1].copy(), src, src, np.broadcast_to(np.eye(3), (2, 3, 3)).copy(),
                   np.zeros(2), np.zeros(2))
        g = g @ step  # the kinematic backend's exact integration of the constant twist
    assert ages == set(range(37, 57))  # 0.37 s old, up to one 0.2 s period older
    assert worst < 1e-9, worst


@pytest.mark.parametrize("links, where, what", [
    ({"latency": 0.1}, "links.latency", "unknown key"),
    ({"latency_s": -0.1}, "links.latency_s", "must not be negative"),
    ({"loss": 1.5}, "links.loss", "must be <= 1"),
    ({"rate_hz": 500}, "links.rate_hz", "at most one message per control step"),
    ({"burst_loss": {"p_enter": 0.1}}, "links.burst_loss.p_exit", "missing required key"),
    ({"burst_loss": {"p_enter": 0.1, "p_exit": 0}}, "links.burst_loss.p_exit", "must be positive"),
    ({"fallback": "circle"}, "links.fallback", "must be one of hold, level"),
    ({"latency_s": 0.8, "timeout_s": 0.5}, "links.timeout_s", "the follower would never leave its fallback"),
    ({"outages": [[3, 1]]}, "links.outages[0]", "0 <= start_s < end_s"),
    ({"edges": [{"from": "F1", "to": "F2", "loss": 0.1}]}, "links.edges[0]", "F1 -> F2 is not an edge of the DAG"),
    ({"edges": [{"from": "L", "to": "F9"}]}, "links.edges[0].to", "unknown agent 'F9'"),
    ({"edges": [{"from": "L", "to": "F1"}, {"from": "L", "to": "F1"}]}, "links.edges[1]", "given twice"),
    ({"edges": [{"from": "L", "to": "F1", "timeout_s": 2}]}, "links.edges[0].timeout_s", "unknown key"),
])
def test_bad_links_input_is_one_line_and_exit_2(tmp_path, capsys, links, where, what):
    p = write(tmp_path, yaml.safe_dump(_helix(links=links), sort_keys=False))
    code, out, err = run_cli(capsys, "check", p)
    assert code == 2
    assert err.count("\n") == 1 and err.startswith(f"error: {p}: {where}: ") and what in err, err


@pytest.mark.parametrize("duration, chunk", [(4.0, 10**6), (4.0, 40), (30.0, 16384)])
def test_the_run_size_estimate_counts_the_links_and_estimators(duration, chunk):
    """io/budget.py's knowledge terms against the arrays a run really holds: its CSV columns are the
    recorded ones, and its memory covers every array of the Knowledge and its schedule (by at most
    a factor 2.5: the estimate includes what is transient while the schedule is drawn)."""
    from fwformation.io.budget import knowledge_bytes, knowledge_columns

    sensors = {"gnss": {"rate_hz": 10, "sigma_pos_m": 1.0, "sigma_vel_mps": 0.1, "latency_s": 0.05},
               "attitude": {"sigma_deg": 0.3, "rate_hz": 10}}
    links = {"rate_hz": 20, "latency_s": 0.1, "jitter_s": 0.02, "loss": 0.05}
    scn = parse_scenario(_helix(duration=duration, links=links, sensors=sensors), "helix")
    know = Knowledge(scn)
    C = chunk // scn.dag.n
    know.chunk(C)
    assert knowledge_columns(scn) == len(know.columns(0))
    sch = know.schedule
    held = sum(a.nbytes for a in know.arrays() if isinstance(a, np.ndarray))
    held += sch.down.nbytes + sch.msg_send.nbytes + sch.msg_arrive.nbytes  # (table, the recv view's base, is in arrays())
    cols = know.columns(min(C, scn.n_steps + 1)).values()
    handed = sum(c.nbytes for c in cols if c.base is None)  # the link columns; the rest are views of the block
    est = knowledge_bytes(scn, C)
    assert held + handed <= est <= 2.5 * (held + handed)
    plain = parse_scenario(_helix(duration=duration), "helix")
    assert knowledge_columns(plain) == 0 and knowledge_bytes(plain, C) == 0.0


def test_a_refusal_for_the_links_memory_names_the_links_keys(tmp_path, capsys):
    """Found by fuzzing: a latency of an hour at a fine step needs a long delivery ring; the refusal said only
    "memory for the recording" and "shorten it (--duration)", which does not help. It names the links' keys."""
    from helpers import run_cli

    data = _helix(duration=4.0, links={"latency_s": 3600.0, "timeout_s": 7200.0})
    data["dt"] = 0.001
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    code, _, err = run_cli(capsys, "run", path, "--out", tmp_path / "o", "--no-plots", "--max-memory", "200M")
    assert code == 2 and err.count("\n") == 1, err
    assert "of memory for the links' and sensors' schedules and delay rings: see links.latency_s" in err, err
    assert not (tmp_path / "o").exists()
