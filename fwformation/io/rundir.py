"""The output directory of a run: one run at a time, its own files only.

:func:`open_run_dir` makes (or checks) the directory and takes an advisory
lock on it (``fcntl.flock`` of ``DIR/.fwformation.lock``, which holds the
owner's pid): a second ``fwformation run`` (or ``sweep``) into a directory
that is being written exits 2 naming the pid that holds it, before it has
touched anything. The lock goes with the process (the kernel releases it on
any exit, ``SIGKILL`` included; the lock file is removed after a run's last
write, or left empty-handed by a killed one and reused).

Holding the lock, the run then clears what an earlier run left
(:meth:`RunDir.clear_earlier`): ``summary.json`` first (so a directory never
shows a summary beside files it does not describe), then the files a run
writes under fixed names (:data:`RUN_OUTPUTS`), then any temporary
``.*.partial`` file (they can only be a dead process's: the lock is held).
Files of other names are never touched. The run's own files are recorded as
they are written (:meth:`RunDir.wrote`) and are what ``outputs:`` lists.

:func:`check_output_file` vets a path a run will write outside the directory
(``--acmi``) before the run starts: its directory exists and is writable, the
path is not a directory, a FIFO or a device, and is not one of the run's own
outputs.
"""

from __future__ import annotations

import errno
import logging
import os
import re
import stat
from pathlib import Path

from fwformation.errors import InputError, OutputDirBusy

__all__ = ["LOCK_NAME", "RUN_OUTPUTS", "RunDir", "open_run_dir", "check_output_file"]

log = logging.getLogger(__name__)

LOCK_NAME = ".fwformation.lock"
#: the files `fwformation run` writes under fixed names (summary.json first: it is removed first)
RUN_OUTPUTS = ("summary.json", "kinematic.csv", "jsbsim.csv", "mavlink.csv", "comparison.csv", "setpoints.csv",
               "trajectories.png", "projections.png", "relative.png", "errors.png", "wind.png")
_PARTIAL = re.compile(r"^\..+\.partial(\.png)?$")


class RunDir:
    """An output directory this process holds the lock of (see the module docstring)."""

    def __init__(self, path: Path, fd: int):
        self.path = path
        self._fd = fd
        self.outputs: list = []  # names this run wrote, in order

    def clear_earlier(self, names=RUN_OUTPUTS) -> list:
        """Remove an earlier run's files (fixed names and stale temporaries); returns the names removed."""
        gone = []
        for name in names:
            p = self.path / name
            try:
                if p.is_symlink() or p.is_file():
                    p.unlink()
                    gone.append(name)
            except OSError as exc:
                raise InputError(f"{self.path}: cannot remove {name} of an earlier run: {exc.strerror or exc}") from None
        for p in self.path.iterdir():
            if _PARTIAL.match(p.name) and (p.is_file() or p.is_symlink()):
                try:
                    p.unlink()
                    gone.append(p.name)
                except OSError:
                    pass
        if gone:
            log.info("%s: removed an earlier run's %s", self.path, ", ".join(gone))
        return gone

    def wrote(self, name: str) -> None:
        """Note a file of this run (for the ``outputs:`` line)."""
        if name not in self.outputs:
            self.outputs.append(name)

    def release(self) -> None:
        """Remove the lock file and release the lock (after the last write: a run that then takes the
        directory locks a new file, which is right, as this one has finished)."""
        if self._fd is not None:
            try:
                os.unlink(self.path / LOCK_NAME)
            except OSError:
                pass
            os.close(self._fd)  # closing the descriptor releases the flock
            self._fd = None


def open_run_dir(out) -> RunDir:
    """Make ``out`` if needed, check it is a writable directory and lock it for this process.

    Parameters
    ----------
    out : path
        The output directory.

    Returns
    -------
    RunDir
        Holding the lock until :meth:`RunDir.release` (or the process ends).

    Raises
    ------
    InputError
        Not a directory, cannot be made, not writable.
    OutputDirBusy
        Another process holds the lock (its pid in the message).
    """
    import fcntl

    d = Path(out).expanduser()
    if d.exists() and not d.is_dir():
        raise InputError(f"{out}: the output directory is {_kind(d)}, not a directory")
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{out}: cannot create the output directory: {exc.strerror or exc}") from None
    if not os.access(d, os.W_OK | os.X_OK):
        raise InputError(f"{out}: the output directory is not writable")
    lock = d / LOCK_NAME
    try:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NOFOLLOW", 0), 0o666)
    except OSError as exc:
        raise InputError(f"{out}: cannot create the lock file {LOCK_NAME}: {exc.strerror or exc}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        holder = _read_pid(fd)
        os.close(fd)
        if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            who = f"pid {holder}" if holder else "another process"
            raise OutputDirBusy(f"{out}: another fwformation process ({who}) is writing this directory; "
                                "wait for it to end or choose another --out") from None
        raise InputError(f"{out}: cannot lock the output directory: {exc.strerror or exc}") from None
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    except OSError:
        pass  # the lock holds without the pid in it
    return RunDir(d, fd)


def _read_pid(fd: int):
    try:
        text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


def _kind(p: Path) -> str:
    try:
        mode = p.stat().st_mode
    except OSError:
        return "not accessible"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "a file"


def check_output_file(path, flag: str, taken=(), inputs=()) -> Path:
    """Vet a file a run will write (``--acmi``): returns the path; :class:`InputError` with the reason.

    ``taken``: paths the run writes anyway (its directory's outputs and lock), which this one must not be;
    ``inputs``: files the run reads (its scenario), which it must not overwrite.
    """
    try:
        return _check_output_file(path, flag, taken, inputs)
    except OSError as exc:  # a name too long, a loop of links: the path cannot be a file
        raise InputError(f"{flag} {path}: {exc.strerror or exc}") from None


def _check_output_file(path, flag, taken, inputs) -> Path:
    p = Path(path).expanduser()
    if str(path).endswith(os.sep) or (p.exists() and p.is_dir()):
        raise InputError(f"{flag} {path}: is a directory; give a file name")
    if p.exists() and not p.is_file():
        raise InputError(f"{flag} {path}: is {_kind(p)}, not a regular file")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(f"{flag} {path}: the directory {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(f"{flag} {path}: the directory {parent} is not writable")
    real = os.path.realpath(p)
    for t in taken:
        if os.path.realpath(t) == real:
            raise InputError(f"{flag} {path}: is one of the run's own outputs ({Path(t).name})")
    for t in inputs:
        if os.path.realpath(t) == real:
            raise InputError(f"{flag} {path}: is the run's own input ({Path(t).name}); give another file name")
    return p
