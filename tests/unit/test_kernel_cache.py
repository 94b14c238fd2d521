"""One cache stamp for every compiled kernel: editing any kernel file recompiles them all.

Numba keys a cached function on its own file only; the fast lane (fastlane.py)
compiles in code from fastctrl.py, fastap.py and jsbsim_direct.py, so without
this a cached lane would keep running an edited callee's old code.
"""

from __future__ import annotations

from pathlib import Path

import pytest


from fwformation import _kernel_cache
from fwformation.backends.jsbsim import kernels as fastap
from fwformation.formation import kernels as fastctrl
from fwformation.backends.jsbsim import lane as fastlane
from fwformation.backends.jsbsim import direct_io as jsbsim_direct  # noqa: E402
from fwformation.sim import knowledge


def test_every_kernel_module_caches_through_the_kernel_set_locator():
    assert _kernel_cache.INSTALLED
    from fwformation.backends.jsbsim import energy
    from fwformation.sim import pi

    for fn in (fastctrl._step, fastap.path_autopilot, jsbsim_direct.read_nodes, fastlane._tick, knowledge.know_before,
               energy.energy_step, pi.pi_step):
        loc = fn._cache._impl._locator
        assert getattr(type(loc), "_fwformation_kernels", False), fn
        own, kernels = loc.get_source_stamp()
        assert kernels == _kernel_cache.kernel_stamp()
    root = Path(_kernel_cache.__file__).parent
    # every module that caches a compiled function is stamped: Numba's own cache key is the function's file alone,
    # so a kernel calling into another file's kernel would otherwise keep a stale compiled copy of it
    cached = {p.relative_to(root).as_posix() for p in root.rglob("*.py") if "cache=True" in p.read_text(encoding="utf-8")}
    assert cached - {"_kernel_cache.py"} == {Path(p).relative_to(root).as_posix() for p in _kernel_cache.KERNEL_FILES}


def _kernel_files(tmp_path, monkeypatch):
    files = []
    for name in ("a.py", "b.py", "c.py"):
        p = tmp_path / name
        p.write_text("x = 1\n")
        files.append(str(p))
    monkeypatch.setattr(_kernel_cache, "KERNEL_FILES", tuple(files))
    monkeypatch.setattr(_kernel_cache, "_first_seen", {})
    monkeypatch.setattr(_kernel_cache, "_changed", [])
    return files


def test_the_stamp_changes_when_any_kernel_file_changes(tmp_path, monkeypatch):
    """A new process (nothing seen yet) on an edited file gets a new stamp, for each of the files."""
    files = _kernel_files(tmp_path, monkeypatch)
    before = _kernel_cache.kernel_stamp()
    assert _kernel_cache.kernel_stamp() == before  # stable
    for p in files:
        old = open(p).read()
        with open(p, "w") as fh:
            fh.write(old + "# edited\n")
        monkeypatch.setattr(_kernel_cache, "_first_seen", {})  # the next process
        now = _kernel_cache.kernel_stamp()
        assert now != before, p
        assert _kernel_cache.kernel_stamp() == now
        before = now


def test_a_file_changed_under_a_running_process_gives_it_a_stamp_nobody_else_has(tmp_path, monkeypatch, caplog):
    """The race that served a stale lane: a process that imported one kernel file before an edit and another
    after it would have compiled old code under the new files' stamp, and a later process loaded it as fresh."""
    files = _kernel_files(tmp_path, monkeypatch)
    before = _kernel_cache.kernel_stamp()
    with open(files[1], "a") as fh:
        fh.write("# edited while the process runs\n")
    with caplog.at_level("WARNING", logger=_kernel_cache.__name__):
        moved = _kernel_cache.kernel_stamp()
        assert _kernel_cache.kernel_stamp() == moved  # one stamp for the rest of the process, said once
    assert sum("changed while this process runs" in r.getMessage() for r in caplog.records) == 1
    monkeypatch.setattr(_kernel_cache, "_first_seen", {})
    fresh = _kernel_cache.kernel_stamp()  # a process started after the edit
    assert moved not in (before, fresh) and fresh != before
    monkeypatch.setattr(_kernel_cache, "_changed", [])
    monkeypatch.setattr(_kernel_cache, "_first_seen", {})
    with open(files[1], "a") as fh:
        fh.write("# again\n")
    assert _kernel_cache.kernel_stamp() not in (moved, fresh, before)


def test_functions_outside_the_kernel_files_keep_numbas_locator(tmp_path):
    from numba.core import caching

    impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl")
    locator = impl._locator_classes[0]
    assert getattr(locator, "_fwformation_kernels", False)

    def f():
        return 1

    assert locator.from_function(f, str(tmp_path / "elsewhere.py")) is None
