"""Numba's on-disk cache for the compiled kernels, invalidated as a whole.

Numba keys a cached function on its own source file only. The kernels call
each other across files (the fast lane in ``backends/jsbsim/lane.py`` compiles in the
controller of ``formation/kernels.py``, the inner loop of ``backends/jsbsim/kernels.py`` and the
property I/O of ``backends/jsbsim/direct_io.py`` and the links and estimators of
``sim/knowledge.py`` and the leader's air-mass reference of ``sim/airmass.py``; the P-RTI table of ``formation/prti_kernels.py`` uses the geometry kernels),
so after an edit of one file a cached
caller elsewhere would keep running the old code. Importing this module
(every kernel module does, before its first ``@njit``) puts in front of
Numba's cache locators one that, for functions of those files, adds to the
usual source stamp a hash of all of them: change any, and every kernel is
compiled afresh once.

It uses Numba's cache-locator interface (``numba.core.caching``); should that
change, nothing breaks but this refinement: the kernels are then cached as
Numba does by default.
"""

from __future__ import annotations

import hashlib
import logging
import os
import uuid

log = logging.getLogger(__name__)

_HERE = os.path.dirname(os.path.abspath(__file__))
KERNEL_FILES = tuple(os.path.join(_HERE, *f.split("/")) for f in (
    "geometry/kernels.py", "geometry/lie.py", "formation/kernels.py", "backends/jsbsim/kernels.py",
    "backends/jsbsim/direct_io.py", "backends/jsbsim/lane.py", "backends/atmosphere.py",
    "formation/prti_kernels.py", "sim/knowledge.py", "backends/jsbsim/energy.py", "sim/pi.py",
    "formation/laws.py", "formation/control.py", "formation/feasibility.py", "config/links.py", "sim/argtable.py",
    "sim/airmass.py"))


def kernel_stamp() -> str:
    """A hash of every kernel module's source, as this process first saw it.

    The stamp is taken when a kernel is decorated, at its module's import, and the modules import
    lazily (the fast lane only when a run takes it), so a process can hold one file's old code
    while another's import hashes the files on disk. Should a kernel file change under a running
    process (an edit, a checkout or a reinstall during a long sweep), what it compiles from then on
    may mix old and new code: it gets a stamp of its own (:func:`_changed_stamp`), which no other
    process's cache matches, instead of the new files' hash, under which a later process would load
    that mixture as fresh.
    """
    h = hashlib.sha256()
    for path in KERNEL_FILES:
        st = os.stat(path)
        key = (st.st_mtime_ns, st.st_size)
        seen = _first_seen.get(path)
        if seen is None:
            seen = _first_seen[path] = (key, _file_hash(path))
        elif seen[0] != key:
            return _changed_stamp(path)
        h.update(seen[1])
    return h.hexdigest()


#: each kernel file as this process first saw it: path -> ((mtime_ns, size), sha256 of its bytes)
_first_seen: dict = {}
_changed: list = []


def _file_hash(path) -> bytes:
    with open(path, "rb") as fh:
        return hashlib.sha256(fh.read()).digest()


def _changed_stamp(path) -> str:
    """This process's own stamp once a kernel file changed under it (logged once)."""
    if not _changed:
        log.warning("%s changed while this process runs: the kernels it compiles from now on are not cached "
                    "for other processes", path)
        _changed.append(f"changed-under-process:{os.getpid()}:{uuid.uuid4().hex}")
    return _changed[0]


def _install() -> bool:
    try:
        from numba.core import caching
    except ImportError:  # pragma: no cover - numba is a declared dependency
        return False
    impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)  # 0.68 / older
    base = getattr(caching, "_CacheLocator", None)
    if impl is None or base is None or not isinstance(getattr(impl, "_locator_classes", None), list):
        log.debug("numba's cache locators are not where expected: default kernel caching")
        return False
    if any(getattr(c, "_fwformation_kernels", False) for c in impl._locator_classes):
        return True

    class KernelSetLocator(base):
        """Numba's own locator for the function, with the kernel set's hash in the source stamp."""

        _fwformation_kernels = True

        def __init__(self, inner):
            self._inner = inner

        @classmethod
        def from_function(cls, py_func, py_file):
            if os.path.abspath(py_file) not in KERNEL_FILES:
                return None
            for other in impl._locator_classes:
                if other is cls:
                    continue
                inner = other.from_function(py_func, py_file)
                if inner is not None:
                    return cls(inner)
            return None

        def ensure_cache_path(self):
            self._inner.ensure_cache_path()

        def get_cache_path(self):
            return self._inner.get_cache_path()

        def get_source_stamp(self):
            return (self._inner.get_source_stamp(), kernel_stamp())

        def get_disambiguator(self):
            return self._inner.get_disambiguator()

    impl._locator_classes.insert(0, KernelSetLocator)
    return True


INSTALLED = _install()
