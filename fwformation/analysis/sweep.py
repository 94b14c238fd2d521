"""Parameter sweeps and Monte Carlo over seeds, executed on Dask.

A sweep is the cartesian product of the ``--set`` values times the seeds. Each
point is one independent run through the same code as ``fwformation run``:
:func:`fwformation.config.scenario.parse_scenario`, the
:func:`fwformation.formation.ideal.check_scenario` gate, :func:`fwformation.sim.loop.simulate`
and :func:`fwformation.io.report.follower_metrics`.

``--set`` keys are dotted paths into the scenario's YAML mapping, with list
indices (``controller.kp``, ``agents[1].offset[0]``); each comma-separated
value (commas inside ``[...]``, ``{...}`` or quotes do not split) is read with
``yaml.safe_load``. The values are applied to a deep copy of the scenario's
raw mapping, which is then validated again by ``parse_scenario``: a key the
schema does not know, or a bad value, is the usual one-line ``FILE: key:
message`` (exit 2), before anything runs.

Execution. The work function :func:`run_one` is a module-level function of
plain data (the effective YAML mapping, the seed, the options) that re-parses
the scenario itself, so it runs the same on a ``concurrent.futures`` process
pool and on Dask workers, local or remote (remote workers need the same
fwformation installed). :func:`run_tasks` submits to either.

Results. Each run is identified by :func:`run_hash`, a SHA-256 over the
effective scenario mapping (the ``--set`` values, ``seed`` and ``duration``
included), the backend and the fwformation version: editing the scenario
file, or upgrading, is a different experiment. The client writes each result
as it arrives to ``DIR/runs/<hash>.json`` (atomically); a rerun of the same
command skips runs whose file is there, and ``sweep.csv``, ``sweep.json`` and
the figures are assembled from those files. Run statuses: ``ok``, ``fault``
(the run ended early; metrics are over the recorded part), ``infeasible``
(the ``check`` gate refused it; ``--allow-infeasible`` runs it, and reruns
earlier refusals), ``error`` (an exception in the worker or a lost worker,
with its reason; rerun with ``--retry-errors``).
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import logging
import math
import os
import re
import socket
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import yaml

from fwformation import __version__
from fwformation.analysis.sweep_plots import plot_sweep
from fwformation.io.report import write_text_atomic
from fwformation.config.scenario import MAX_SEED, ScenarioError, load_scenario, parse_scenario
from fwformation.errors import SweepError

__all__ = [
    "SweepError",
    "SetSpec",
    "SweepRun",
    "SweepPlan",
    "STATUSES",
    "parse_key",
    "split_values",
    "parse_set",
    "apply_value",
    "run_hash",
    "make_plan",
    "run_one",
    "run_tasks",
    "pending_runs",
    "load_results",
    "worst_rms",
    "write_outputs",
    "dask_client",
]

log = logging.getLogger(__name__)

#: the most runs one sweep plans (its plan and results are held in memory: about 5 kB a run)
MAX_SWEEP_RUNS = 100_000

#: bump when the per-run result changes meaning: older results are then not reused
RESULT_FORMAT = 1
STATUSES = ("ok", "fault", "infeasible", "error")


# ------------------------------------------------------------------- --set
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_\-]*")


def parse_key(key: str) -> tuple:
    """``"agents[1].offset[0]"`` -> ``("agents", 1, "offset", 0)``."""
    toks: list = []
    i, n = 0, len(key)
    if not key:
        raise SweepError("--set: empty key before '='")
    while i < n:
        if key[i] == "[":
            j = key.find("]", i)
            if j < 0 or not (key[i + 1:j].isascii() and key[i + 1:j].isdigit()):  # not '²' or a full-width digit
                raise SweepError(f"--set {key}: bad list index at {key[i:]!r} (expected [N] with N >= 0)")
            toks.append(int(key[i + 1:j]))
            i = j + 1
        else:
            if toks:
                if key[i] != ".":
                    raise SweepError(f"--set {key}: expected '.' or '[' at {key[i:]!r}")
                i += 1
            m = _NAME.match(key, i)
            if not m:
                raise SweepError(f"--set {key}: expected a key name at {key[i:]!r}")
            toks.append(m.group(0))
            i = m.end()
    if not isinstance(toks[0], str):
        raise SweepError(f"--set {key}: a key path starts with a name, not an index")
    return tuple(toks)


def key_text(path: tuple) -> str:
    """The canonical spelling of a key path, as scenario errors spell it."""
    out = ""
    for t in path:
        out += f"[{t}]" if isinstance(t, int) else (f".{t}" if out else t)
    return out


def split_values(text: str) -> list[str]:
    """Split at commas that are not inside brackets, braces or quotes."""
    parts, depth, quote, cur = [], 0, None, []
    for ch in text:
        if quote:
            cur.append(ch)
            if ch == quote:
                quote = None
            continue
        if ch in "'\"":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    parts.append("".join(cur).strip())
    return parts


@dataclass(frozen=True)
class SetSpec:
    """One ``--set KEY=V1,V2,...``: the key path and its values (text as given, and parsed)."""

    key: str
    path: tuple
    texts: tuple
    values: tuple


def parse_set(arg: str) -> SetSpec:
    """Parse one ``--set`` argument; :class:`SweepError` with a one-line reason."""
    if "=" not in arg:
        raise SweepError(f"--set {arg}: expected KEY=VALUE[,VALUE...] (no '=')")
    key, _, rest = arg.partition("=")
    key = key.strip()
    path = parse_key(key)
    texts = split_values(rest)
    if any(t == "" for t in texts):
        raise SweepError(f"--set {key}: empty value in {rest!r}")
    values = []
    for t in texts:
        from fwformation.config.yamlread import BoundedLoader
        from fwformation.errors import YamlLimitError

        try:
            values.append(_plain(yaml.load(t, Loader=BoundedLoader)))  # noqa: S506 - a safe loader, bounded
        except YamlLimitError as exc:
            raise SweepError(f"--set {key}: value {t[:60]!r}: {exc.message}") from None
        except yaml.YAMLError as exc:
            problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
            raise SweepError(f"--set {key}: value {t[:60]!r} is not valid YAML: {problem}") from None
    if len(set(texts)) != len(texts):
        raise SweepError(f"--set {key}: a value is repeated in {rest!r}")
    return SetSpec(key_text(path), path, tuple(texts), tuple(values))


def apply_value(data, path: tuple, value, file: str, label: str | None = None) -> None:
    """Set ``data[path] = value`` in place (a new key is added; parse_scenario judges it).

    A missing intermediate mapping is created; list indices must exist.
    Raises :class:`ScenarioError` (``FILE: key: message``) where the path cannot be followed.
    """
    label = label or f"--set {key_text(path)}"
    node = data
    for depth, tok in enumerate(path):
        last = depth == len(path) - 1
        where = key_text(path[: depth + 1])
        if isinstance(tok, int):
            if not isinstance(node, list):
                raise ScenarioError(file, key_text(path[:depth]) or where, f"is not a list, cannot take index [{tok}] (from {label})")
            if tok >= len(node):
                raise ScenarioError(file, where, f"no such item: the list has {len(node)} (from {label})")
        else:
            if not isinstance(node, dict):
                raise ScenarioError(file, key_text(path[:depth]), f"is not a mapping, cannot take key {tok!r} (from {label})")
            if not last and tok not in node:
                node[tok] = {}
        if last:
            node[tok] = copy.deepcopy(value)
        else:
            node = node[tok]


def _plain(obj):
    """The YAML mapping as plain dicts and lists (no line-number subclasses); depth-bounded by the loader."""
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_plain(v) for v in obj]
    return obj


def _canonical(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True, default=str)


def run_hash(data: dict, backend: str) -> str:
    """The stable id of one run: 16 hex digits of SHA-256 over what determines its result."""
    key = {"format": RESULT_FORMAT, "version": __version__, "backend": backend, "scenario": _plain(data)}
    return hashlib.sha256(_canonical(key).encode("utf-8")).hexdigest()[:16]


# -------------------------------------------------------------------- plan
@dataclass
class SweepRun:
    """One point of the sweep: its parameter values, seed and the effective scenario mapping."""

    hash: str
    params: dict  # key -> value text as given on the command line
    values: dict  # key -> parsed value
    seed: int
    data: dict  # plain mapping, --set values, seed and duration applied

    def task(self, plan: "SweepPlan") -> dict:
        """The plain-data argument of :func:`run_one`."""
        return {
            "hash": self.hash,
            "file": plan.file,
            "data": self.data,
            "params": self.params,
            "seed": self.seed,
            "backend": plan.backend,
            "allow_infeasible": plan.allow_infeasible,
            "acmi": plan.acmi,
        }


@dataclass
class SweepPlan:
    """Every run of a sweep, in order: parameter combinations (first --set slowest), then seeds."""

    file: str
    name: str
    sets: tuple
    seeds: tuple
    duration_s: float
    backend: str
    allow_infeasible: bool = False
    acmi: dict | None = None  # {"origin": (lat, lon, alt), "rate_hz": r} to write one .acmi per run
    runs: list = field(default_factory=list)

    def describe(self) -> str:
        """The plan in words, e.g. ``"3 values of control.kp x 2 seeds"``."""
        parts = [f"{len(s.values)} value{'s' if len(s.values) != 1 else ''} of {s.key}" for s in self.sets]
        parts.append(f"{len(self.seeds)} seed{'s' if len(self.seeds) != 1 else ''}")
        return " x ".join(parts)


def _attribute(exc: ScenarioError, assigned: list) -> ScenarioError:
    """Say which --set (or --duration) put the offending value there; drop the file's line number then."""
    if not assigned:
        return exc
    hit = [label for key, label in assigned
           if exc.path == key or exc.path.startswith((key + ".", key + "[")) or key.startswith((exc.path + ".", exc.path + "["))]
    rest = [label for _, label in assigned if label not in hit]
    if hit:
        note = f"from {', '.join(hit)}" + (f"; with {', '.join(rest)}" if rest else "")
        return ScenarioError(exc.file, exc.path, f"{exc.message} ({note})")
    return ScenarioError(exc.file, exc.path, f"{exc.message} (with {', '.join(rest)})", exc.line)


def make_plan(scenario_path, set_args, seeds, *, duration=None, backend="kinematic",
              allow_infeasible=False, acmi=None, max_bytes: int | None = None) -> SweepPlan:
    """Parse the ``--set`` arguments and validate every parameter combination.

    Parameters
    ----------
    scenario_path : path
        The scenario file.
    set_args : list of str
        ``KEY=V1,V2,...`` strings.
    seeds : sequence of int
        The seeds of each combination.
    duration : float, optional
        Overrides the scenario's duration in every run.

    Raises
    ------
    SweepError
        Bad ``--set`` syntax or a key given twice.
    ScenarioError
        A file problem, or a combination the scenario schema rejects.
    """
    file = str(scenario_path)
    base = load_scenario(scenario_path) if max_bytes is None else load_scenario(scenario_path, max_bytes)
    specs = [parse_set(a) for a in set_args]
    seen = set()
    for s in specs:
        if s.key in seen:
            raise SweepError(f"--set {s.key}: given twice (put all its values in one --set)")
        seen.add(s.key)
        if s.key == "seed" or s.path[0] == "seed":
            raise SweepError("--set seed: the seeds are set with --seeds N and --first-seed K")
        if duration is not None and s.path[0] == "duration":
            raise SweepError("--set duration: conflicts with --duration (use one of them)")
    n_runs = math.prod(len(s.values) for s in specs) * len(seeds)  # before anything is built (seeds: a range)
    if n_runs > MAX_SWEEP_RUNS:
        raise SweepError(f"the sweep would plan {n_runs:,} runs, over the {MAX_SWEEP_RUNS:,} one sweep holds: split it "
                         "into sweeps of fewer seeds (--first-seed K --seeds N) or fewer --set values")
    seeds = tuple(int(x) for x in seeds)
    if not seeds:
        raise SweepError("--seeds: at least one seed is needed")
    if any(x < 0 for x in seeds):
        raise SweepError("--first-seed: seeds must be >= 0")
    if max(seeds) > MAX_SEED:
        raise SweepError(f"--first-seed, --seeds: the seeds must be at most 2**63 - 1, the last would be {max(seeds)}")
    plan = SweepPlan(file, base.name, tuple(specs), seeds, base.duration_s, backend, allow_infeasible, acmi)
    for combo in itertools.product(*(range(len(s.values)) for s in specs)):
        data = copy.deepcopy(base.raw)
        assigned = []
        for s, i in zip(specs, combo):
            label = f"--set {s.key}={s.texts[i]}"
            apply_value(data, s.path, s.values[i], file, label)
            assigned.append((s.key, label))
        if duration is not None:
            data["duration"] = float(duration)
            assigned.append(("duration", f"--duration {duration:g}"))
        try:
            scn = parse_scenario(data, file)
        except ScenarioError as exc:
            raise _attribute(exc, assigned) from None
        plan.duration_s = scn.duration_s if duration is not None else plan.duration_s
        params = {s.key: s.texts[i] for s, i in zip(specs, combo)}
        values = {s.key: s.values[i] for s, i in zip(specs, combo)}
        plain = _plain(data)
        for seed in seeds:
            d = copy.deepcopy(plain)
            d["seed"] = seed
            plan.runs.append(SweepRun(run_hash(d, backend), params, values, seed, d))
    if duration is not None:
        plan.duration_s = float(duration)
    return plan


# ------------------------------------------------------------- the work


def _base_result(task: dict) -> dict:
    return {
        "format": RESULT_FORMAT,
        "hash": task["hash"],
        "params": dict(task["params"]),
        "seed": task["seed"],
        "backend": task["backend"],
        "duration_s": task["data"].get("duration") if isinstance(task.get("data"), dict) else None,
        "status": "error",
        "message": "",
        "wall_s": 0.0,
        "t_end_s": None,
        "followers": {},
        "root": {},
        "host": socket.gethostname(),
        "pid": os.getpid(),
    }


def run_one(task: dict) -> dict:
    """One run of a sweep, from plain data; never raises for a failing run.

    Parameters
    ----------
    task : dict
        ``hash``, ``file``, ``data`` (the effective scenario mapping), ``params``,
        ``seed``, ``backend``, ``allow_infeasible`` and ``acmi`` (None, or the
        options of :func:`fwformation.io.acmi.acmi_text`), as made by
        :meth:`SweepRun.task`.

    Returns
    -------
    dict
        JSON-ready: ``status`` (ok | fault | infeasible | error), ``message``,
        ``wall_s``, per-agent ``followers``/``root`` metrics of
        :func:`fwformation.io.report.follower_metrics`, and ``acmi_text`` when asked.
    """
    t0 = time.perf_counter()
    res = _base_result(task)
    try:
        from fwformation.backends import get_backend
        from fwformation.formation.ideal import check_scenario
        from fwformation.sim.loop import simulate
        from fwformation.sim.recorder import MetricsSink, Recorder

        scn = parse_scenario(task["data"], task["file"])
        rep = check_scenario(scn)
        problem = rep.first_problem()
        if problem and not task.get("allow_infeasible"):
            res["status"], res["message"] = "infeasible", problem
            return res
        # streamed: the worker keeps the metrics' series (8 bytes per step and agent) and the ACMI text, not the run
        sink = MetricsSink()
        sinks = [sink]
        buf = None
        if task.get("acmi") is not None:
            from fwformation.io.acmi import AcmiSink, _TextBuffer

            buf = _TextBuffer()
            sinks.append(AcmiSink(buf, title=f"{scn.name} seed {scn.seed}", **task["acmi"]))
        rec = simulate(scn, get_backend(task["backend"]), recorder=Recorder(sinks))
        metrics = sink.metrics() if sink.meta is not None else {}
        res["followers"] = {k: v for k, v in metrics.items() if v["role"] == "follower"}
        res["root"] = {k: v for k, v in metrics.items() if v["role"] == "root"}
        res["t_end_s"] = float(sink.t_last) if sink.meta is not None and sink.rows else 0.0
        res["sim_wall_s"] = round(rec.wall_s, 4)
        if rec.status == "ok":
            res["status"] = "ok"
        elif rec.status == "fault":
            res["status"] = "fault"
            res["message"] = rec.message + (f" ({rec.fault_agent})" if rec.fault_agent else "")
            res["fault"] = {"message": rec.message, "agent": rec.fault_agent, "t_s": rec.fault_time_s}
        else:  # interrupted inside a worker: not a result to keep
            res["status"], res["message"] = "error", f"the run was {rec.status}: {rec.message}"
        if buf is not None:
            res["acmi_text"] = buf.text()
    except Exception as exc:  # noqa: BLE001 - a failing run is a result, the sweep goes on
        res["status"] = "error"
        res["message"] = f"{type(exc).__name__}: {exc}"
        res["traceback"] = traceback.format_exc(limit=8)
    finally:
        res["wall_s"] = round(time.perf_counter() - t0, 4)
    return res


def _lost_result(task: dict, exc: BaseException) -> dict:
    """The result of a run whose worker failed outside run_one (killed, unpicklable, lost)."""
    res = _base_result(task)
    res["host"], res["pid"] = None, None
    res["message"] = f"the worker failed: {type(exc).__name__}: {exc}"
    return res


# ---------------------------------------------------------- result files


def run_path(out: Path, h: str) -> Path:
    """Where the run with hash ``h`` keeps its result: ``OUT/runs/H.json``."""
    return Path(out) / "runs" / f"{h}.json"


def acmi_path(out: Path, h: str) -> Path:
    """Where the run with hash ``h`` keeps its Tacview recording: ``OUT/acmi/H.acmi``."""
    return Path(out) / "acmi" / f"{h}.acmi"


def store_result(out: Path, res: dict) -> Path:
    """Write one result (and its ACMI text, if any) under ``out``; the JSON last."""
    out = Path(out)
    text = res.pop("acmi_text", None)
    if text is not None:
        p = acmi_path(out, res["hash"])
        p.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(p, text)
        res["acmi"] = str(p.relative_to(out))
    p = run_path(out, res["hash"])
    p.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(p, json.dumps(res, indent=1, allow_nan=False) + "\n")
    return p


def _read_result(path: Path):
    try:
        res = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as exc:
        log.warning("%s: unreadable result, the run will be done again: %s", path, exc)
        return None
    if not isinstance(res, dict) or res.get("format") != RESULT_FORMAT or res.get("status") not in STATUSES:
        log.warning("%s: not a result of this version, the run will be done again", path)
        return None
    return res


def load_results(plan: SweepPlan, out) -> dict:
    """The stored results of the plan's runs: hash -> result (runs without a file are absent)."""
    out = Path(out)
    found = {}
    for r in plan.runs:
        res = _read_result(run_path(out, r.hash))
        if res is not None:
            found[r.hash] = res
    return found


def pending_runs(plan: SweepPlan, out, *, retry_errors: bool = False) -> list:
    """The runs of the plan still to do: no stored result, or one to redo.

    A result is redone when it is an ``error`` and ``retry_errors``; when it is
    ``infeasible`` and the plan allows infeasible runs; when the plan asks for
    ACMI files and the run's file is missing.
    """
    out = Path(out)
    done = load_results(plan, out)
    todo = []
    for r in plan.runs:
        res = done.get(r.hash)
        if res is None:
            todo.append(r)
        elif retry_errors and res["status"] == "error":
            todo.append(r)
        elif plan.allow_infeasible and res["status"] == "infeasible":
            todo.append(r)
        elif plan.acmi is not None and not acmi_path(out, r.hash).is_file():
            todo.append(r)
    return todo


# -------------------------------------------------------------- executing
def _is_dask(executor) -> bool:
    return type(executor).__module__.split(".")[0] == "distributed"


def run_tasks(tasks: list, out, executor, progress: Callable[[int], None] | None = None,
              on_result: Callable[[dict], None] | None = None) -> list:
    """Submit :func:`run_one` for every task and store each result as it arrives.

    Parameters
    ----------
    tasks : list of dict
        :meth:`SweepRun.task` dicts.
    out : path
        The sweep directory (results go to ``out/runs``).
    executor : distributed.Client or concurrent.futures.Executor
        Where to run. Nothing else is needed: Dask schedules, retries lost workers
        and balances the load.
    progress : callable, optional
        Called with 1 after each stored result.
    on_result : callable, optional
        Called with each result after it is stored.

    Returns
    -------
    list of dict
        The new results, in the order they completed.
    """
    out = Path(out)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    if not tasks:
        return []
    if _is_dask(executor):
        from distributed import as_completed

        futures = {executor.submit(run_one, t, key=f"fwformation-run-{t['hash']}", pure=False): t for t in tasks}
    else:
        from concurrent.futures import as_completed

        futures = {executor.submit(run_one, t): t for t in tasks}
    results = []
    try:
        for fut in as_completed(list(futures)):
            task = futures[fut]
            try:
                res = fut.result()
            except Exception as exc:  # noqa: BLE001 - a lost worker is a failed run, not a failed sweep
                res = _lost_result(task, exc)
            if res["status"] != "ok":
                log.warning("run %s (%s, seed %s): %s: %s", task["hash"], _params_text(task["params"]), task["seed"], res["status"], res["message"])
            store_result(out, res)
            results.append(res)
            if progress is not None:
                progress(1)
            if on_result is not None:
                on_result(res)
    except BaseException:
        for f in futures:
            f.cancel()
        raise
    return results


def _params_text(params: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in params.items()) or "no --set"


def _worker_version() -> str:
    """fwformation's version where this runs (asked of every worker of a remote scheduler)."""
    try:
        from fwformation import __version__ as v
    except ImportError:
        return "none (not installed)"
    return v


class _workers_ignore_signals:
    """SIGINT and SIGTERM ignored while the local workers are started: they inherit that across their exec,
    so a Ctrl-C (sent by the terminal to every process of the group) stops the sweep through this process
    alone, which then shuts the cluster down, instead of every worker printing its own tracebacks."""

    def __enter__(self):
        import signal
        import threading

        self.saved = {}
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self.saved[s] = signal.signal(s, signal.SIG_IGN)
        return self

    def __exit__(self, *exc):
        import signal

        for s, h in self.saved.items():
            signal.signal(s, h)
        return False


def check_scheduler_address(address: str) -> str:
    """``address`` if it has the form of a Dask scheduler address (``tcp://HOST:PORT``, or ``HOST:PORT``), without
    connecting: so that a mistyped one is refused before anything is planned or written.

    Raises
    ------
    SweepError
        Not an address Dask can connect to: an unknown scheme, no host, no port, or a port outside 1-65535.
    """
    from distributed.comm import get_address_host_port

    def refuse(why: str):
        raise SweepError(f"--scheduler: {address!r} is not a Dask scheduler address such as tcp://HOST:8786 ({why})")

    try:
        host, port = get_address_host_port(str(address))
    except (ValueError, TypeError) as exc:
        refuse(str(exc))
    if not host:
        refuse("no host")
    if not 1 <= port <= 65535:
        refuse(f"port {port} is outside 1-65535")
    return address


class dask_client:
    """A Dask client as a context manager: a LocalCluster of worker processes, or an existing scheduler.

    Parameters
    ----------
    workers : int, optional
        Local worker processes (one thread each); default ``os.cpu_count()``.
    scheduler : str, optional
        The address of a running scheduler (``tcp://HOST:8786``); ``workers`` is then not used.
    """

    def __init__(self, workers: int | None = None, scheduler: str | None = None):
        self.workers = workers
        self.scheduler = scheduler
        self.cluster = None
        self.client = None

    def __enter__(self):
        from distributed import Client, LocalCluster

        if self.scheduler:
            check_scheduler_address(self.scheduler)
            try:
                self.client = Client(self.scheduler, timeout="20s")
            except (ValueError, TypeError) as exc:  # not an address at all (an unreachable one is an OSError)
                raise SweepError(f"--scheduler: {self.scheduler!r} is not a Dask scheduler address such as "
                                 f"tcp://HOST:8786 ({exc})") from None
            n = len(self.client.scheduler_info().get("workers", {}))
            self.description = f"the Dask scheduler {self.scheduler} ({n} workers now)"
            if n == 0:
                log.warning("the scheduler %s has no workers yet: the runs wait for some", self.scheduler)
            else:
                other = {w: v for w, v in self.client.run(_worker_version).items() if v != __version__}
                if other:
                    self.client.close()
                    raise SweepError(f"--scheduler: workers run another fwformation than this {__version__}: "
                                     + ", ".join(f"{w} has {v}" for w, v in sorted(other.items())[:3]))
        else:
            n = self.workers or os.cpu_count() or 1
            # ":0": the scheduler's HTTP routes on a free port, so that two sweeps can run at once
            with _workers_ignore_signals():  # a terminal's Ctrl-C reaches the whole process group: only we handle it
                self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                            dashboard_address=":0", silence_logs=logging.ERROR)
            self.client = Client(self.cluster)
            self.description = f"a local Dask cluster of {n} worker process{'es' if n != 1 else ''}"
        log.info("sweep on %s", self.description)
        return self.client

    def __exit__(self, *exc):
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()
        return False


# ---------------------------------------------------------------- outputs
def worst_rms(res: dict):
    """The largest follower ``pos_err_rms_m`` of a result (None without followers' metrics)."""
    vals = [m.get("pos_err_rms_m") for m in res.get("followers", {}).values()]
    vals = [v for v in vals if v is not None]
    return max(vals) if vals else None


def _worst_follower(res: dict):
    best, who = None, None
    for aid, m in res.get("followers", {}).items():
        v = m.get("pos_err_rms_m")
        if v is not None and (best is None or v > best):
            best, who = v, aid
    return who


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return str(v)


def _percentile(xs, q):
    import numpy as np

    return float(np.percentile(np.asarray(xs, dtype=float), q)) if xs else None


#: the confidence of the p90's bounds in the summary (:mod:`fwformation.analysis.stats`)
P90_CONFIDENCE = 0.95


def _stats(results: list) -> dict:
    from fwformation.analysis.stats import quantile_bounds

    worst = [w for w in (worst_rms(r) for r in results if r["status"] == "ok") if w is not None]
    counts = {s: sum(1 for r in results if r["status"] == s) for s in STATUSES}
    # (a non-finite value, which the metrics never give, leaves the bounds unknown rather than dropped from them)
    b = quantile_bounds(worst, 0.9, P90_CONFIDENCE) if all(math.isfinite(w) for w in worst) else None
    return {
        "runs": len(results),
        **counts,
        "median_worst_rms_m": _percentile(worst, 50),
        "p90_worst_rms_m": _percentile(worst, 90),
        # distribution-free one-sided bounds on the p90 of the distribution the runs were drawn from (None: too
        # few runs for that side; an upper bound at 95 % needs 29)
        "p90_worst_rms_bounds_m": [b.lower, b.upper] if b else [None, None],
        "max_worst_rms_m": max(worst) if worst else None,
    }


def write_outputs(plan: SweepPlan, out, *, plots: bool = True, extra: dict | None = None) -> dict:
    """Assemble ``sweep.csv``, ``sweep.json`` and the figures from the stored results.

    Returns
    -------
    dict
        The summary written to ``sweep.json``.
    """
    import csv
    import io

    out = Path(out)
    stored = load_results(plan, out)
    rows = [(r, stored[r.hash]) for r in plan.runs if r.hash in stored]
    followers, metric_names = [], []
    for _, res in rows:
        for aid, m in res.get("followers", {}).items():
            if aid not in followers:
                followers.append(aid)
            for name in m:
                if name != "role" and name not in metric_names:
                    metric_names.append(name)
    keys = [s.key for s in plan.sets]
    header = ["run", *keys, "seed", "status", "message", "wall_s", "t_end_s", "worst_follower", "worst_pos_err_rms_m"]
    if plan.acmi is not None:
        header.append("acmi")
    header += [f"{f}.{m}" for f in followers for m in metric_names]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for run, res in rows:
        row = [run.hash, *(run.params[k] for k in keys), run.seed, res["status"], res.get("message", ""),
               _cell(res.get("wall_s")), _cell(res.get("t_end_s")), _cell(_worst_follower(res)), _cell(worst_rms(res))]
        if plan.acmi is not None:
            row.append(res.get("acmi", ""))
        for f in followers:
            m = res.get("followers", {}).get(f, {})
            row += [_cell(m.get(name)) for name in metric_names]
        w.writerow(row)
    write_text_atomic(out / "sweep.csv", buf.getvalue())

    results = [res for _, res in rows]
    by_param = {}
    for s in plan.sets:
        by_param[s.key] = {t: _stats([res for run, res in rows if run.params[s.key] == t]) for t in s.texts}
    combos = {}
    for run, res in rows:
        combos.setdefault(tuple(run.params.items()), []).append(res)
    summary = {
        "scenario": plan.name,
        "source": plan.file,
        "backend": plan.backend,
        "duration_s": plan.duration_s,
        "seeds": list(plan.seeds),
        "sets": {s.key: list(s.texts) for s in plan.sets},
        "planned_runs": len(plan.runs),
        "recorded_runs": len(rows),
        "missing_runs": len(plan.runs) - len(rows),
        "counts": {st: sum(1 for r in results if r["status"] == st) for st in STATUSES},
        "worst_rms_m": _stats(results),
        "by_parameter": by_param,
        "by_combination": [{"params": dict(k), **_stats(v)} for k, v in combos.items()],
        "csv": "sweep.csv",
        "metric": "worst_pos_err_rms_m: the largest follower RMS slot position error of a run (ok runs only in the statistics)",
    }
    if extra:
        summary.update(extra)
    if plots and rows:
        summary["plots"] = _plot(plan, rows, out)
    write_text_atomic(out / "sweep.json", json.dumps(summary, indent=2, allow_nan=False) + "\n")
    return summary


def _plot(plan: SweepPlan, rows: list, out: Path) -> list:
    """The figures (:mod:`fwformation.analysis.sweep_plots`) of the worst-follower RMS errors, grouped by swept key and value."""
    groups = [(s.key, [(t, [worst_rms(res) for run, res in rows if run.params[s.key] == t and res["status"] == "ok"],
                        sum(1 for run, _ in rows if run.params[s.key] == t)) for t in s.texts]) for s in plan.sets]
    if not groups:
        groups = [("all runs", [("all", [worst_rms(res) for _, res in rows if res["status"] == "ok"], len(rows))])]
    return plot_sweep(plan.name, groups, out)


def bounds_text(st: dict) -> str:
    """The p90's bounds for the summary line: ``[95 % bounds L..U]``, ``?`` for a side the runs are too few for."""
    lo, up = st.get("p90_worst_rms_bounds_m") or (None, None)
    if lo is None and up is None:
        return f"[{100 * P90_CONFIDENCE:g} % bounds: too few runs]"
    return f"[{100 * P90_CONFIDENCE:g} % bounds {quantile_text(lo) if lo is not None else '?'}..{quantile_text(up) if up is not None else '?'}]"


def quantile_text(x) -> str:
    """A quantile for the summary table: three significant digits, ``-`` for None, NaN or inf."""
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.3g}"
