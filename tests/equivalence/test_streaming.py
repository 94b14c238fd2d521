"""A streamed recording is the in-memory one: the CSV byte for byte, the metrics, the ACMI text.

``fwformation run`` streams its rows in chunks (``fwformation.sim.recorder``); the library's
default keeps the whole run in memory and ``write_csv``/``follower_metrics``/``acmi_text`` turn
it into files. Both must give the same bytes for any chunk size (small chunks here, so that a
run crosses many hand-offs, a partial last chunk included), on the generic loop and on the
JSBSim fast lane, for a run that ends normally and for one that ends in a fault.
"""

from __future__ import annotations

import numpy as np
import pytest

from fwformation.backends.kinematic import KinematicBackend
from fwformation.config.scenario import load_scenario
from fwformation.io.acmi import AcmiSink, _TextBuffer, acmi_text
from fwformation.io.report import CsvSink, follower_metrics, write_csv
from fwformation.sim.loop import simulate
from fwformation.sim.recorder import MetricsSink, Recorder, ThinSink

from helpers import SMALL, THREE, lane_spy, nan_backend, write


def _streamed(scn, backend_factory, tmp_path, chunk_rows, acmi_rate=10.0):
    csv_path = tmp_path / f"streamed-{chunk_rows}.csv"
    metrics, thin, buf = MetricsSink(), ThinSink(), _TextBuffer()
    sinks = [CsvSink(csv_path), metrics, thin, AcmiSink(buf, rate_hz=acmi_rate, title=scn.name)]
    rec = simulate(scn, backend_factory(), recorder=Recorder(sinks, chunk_rows=chunk_rows))
    return rec, csv_path.read_bytes(), metrics, thin, buf.text()


def _compare(scn, backend_factory, tmp_path, chunks, acmi_rate=10.0):
    whole = simulate(scn, backend_factory())
    ref_csv = write_csv(whole, tmp_path / "whole.csv").read_bytes()
    ref_metrics = follower_metrics(whole)
    ref_acmi = acmi_text(whole, rate_hz=acmi_rate, title=scn.name)
    for c in chunks:
        rec, data, metrics, thin, acmi = _streamed(scn, backend_factory, tmp_path, c, acmi_rate)
        assert (rec.status, rec.message, rec.fault_agent, rec.fault_time_s) == \
            (whole.status, whole.message, whole.fault_agent, whole.fault_time_s), c
        assert rec.n_rows == 0 and rec.streamed == whole.n_rows  # the rows went to the sinks, not into memory
        assert data == ref_csv, f"chunk_rows={c}: the streamed CSV differs"
        assert metrics.metrics() == ref_metrics, c
        assert acmi == ref_acmi, c
        t = thin.recording()
        assert np.array_equal(t.t, whole.t) and np.array_equal(t.g, whole.g)  # small run: every step kept
    return whole


@pytest.mark.parametrize("chunks", [(3, 7, 64, 10**6)])
def test_kinematic_streaming_is_the_in_memory_recording(tmp_path, chunks):
    scn = load_scenario(write(tmp_path, SMALL))
    whole = _compare(scn, KinematicBackend, tmp_path, chunks, acmi_rate=7.0)
    assert whole.status == "ok" and whole.n_rows == 101


def test_a_fault_streams_the_rows_up_to_it(tmp_path):
    Faulty = nan_backend(agent=2, at_step=30)
    scn = load_scenario(write(tmp_path, SMALL))
    whole = _compare(scn, Faulty, tmp_path, (4, 9))
    assert whole.status == "fault" and whole.n_rows == 30


def test_thin_copy_is_bounded_and_keeps_the_ends(tmp_path):
    scn = load_scenario(write(tmp_path, SMALL))  # 101 steps x 3 agents
    thin = ThinSink(budget=60)  # stride ceil(303 / 60) = 6
    simulate(scn, KinematicBackend(), recorder=Recorder([MetricsSink(), thin], chunk_rows=10))
    rec = thin.recording()
    assert thin.stride == 6
    steps = np.round(rec.t / scn.dt_s).astype(int)
    assert steps.tolist() == list(range(0, 101, 6)) + [100]
    whole = simulate(scn, KinematicBackend())
    assert np.array_equal(rec.g, whole.g[steps]) and np.array_equal(rec.pos_err_m, whole.pos_err_m[steps])


@pytest.mark.jsbsim
def test_jsbsim_lane_streaming_is_the_in_memory_recording(tmp_path):
    from fwformation.backends.jsbsim.backend import JSBSimBackend

    scn = load_scenario(write(tmp_path, THREE)).with_duration(3.0)
    with lane_spy() as used:
        whole = _compare(scn, JSBSimBackend, tmp_path, (5, 64))  # 5 rows: one step per chunk, a hand-off every step
    assert used == [True, True, True], "the fast lane was not taken"
    assert whole.status == "ok" and whole.n_rows == 151
    assert whole.extras and "airspeed_mps" in whole.extras  # the lane's extra block, streamed too


_LINKS = {"rate_hz": 25, "latency_s": 0.06, "jitter_s": 0.04, "loss": 0.2, "timeout_s": 0.2,
          "burst_loss": {"p_enter": 0.05, "p_exit": 0.3}}
_SENSORS = {"gnss": {"rate_hz": 10, "sigma_pos_m": 0.8, "sigma_vel_mps": 0.1, "latency_s": 0.05},
            "attitude": {"sigma_deg": 0.5, "rate_hz": 25}}


@pytest.mark.parametrize("extra", [{"links": _LINKS}, {"sensors": _SENSORS}, {"links": _LINKS, "sensors": _SENSORS}])
def test_links_and_estimators_stream_with_the_chunks(tmp_path, extra):
    """The links' and estimators' columns are streamed like the rest (their recording block is the
    recorder's chunk, a ring), the CSV byte for byte the in-memory one, the summary's RMS to rounding."""
    import yaml

    from fwformation.config.scenario import parse_scenario

    raw = yaml.safe_load(THREE)
    raw.update(duration=3.0, **extra)
    scn = parse_scenario(raw, "three")
    whole = _compare(scn, KinematicBackend, tmp_path, (5, 64, 10**6))
    assert whole.status == "ok" and whole.n_rows == 151
    assert "pos_err_seen_m" in whole.extras
    ref = whole.knowledge.summary(whole.n_rows)
    rec, *_ = _streamed(scn, KinematicBackend, tmp_path, 64)
    n = scn.dag.n
    assert rec.knowledge.est.shape[1] == 64 // n  # one chunk of steps, not the run
    got = rec.knowledge.summary(rec.streamed)
    if "estimates" in ref:
        for k, v in ref["estimates"]["agents"].items():
            for name, x in v.items():
                assert got["estimates"]["agents"][k][name] == pytest.approx(x, rel=1e-12, abs=1e-15)
    if "links" in ref:
        assert got["links"] == ref["links"]
