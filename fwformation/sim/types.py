"""The types every backend and the loop share: the backend protocol, its state, the recording.

Frames and units as :mod:`fwformation.geometry.frames` states them: configurations in the shared NED
frame, body twists ``(omega, v)`` in rad/s and m/s.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from fwformation.errors import SimulationFault
from fwformation.geometry.frames import R_to_euler
from fwformation.geometry.lie import se3_inv

__all__ = ["SimulationFault", "ExtraColumns", "BackendState", "Backend", "Recording"]


class ExtraColumns(Mapping):
    """Per-agent extra signals held as one (N, E) array: a read-only mapping name -> (N,) column.

    A backend that returns its extras this way (same ``names`` every step) is
    recorded with one array copy per step instead of one per signal.
    ``index`` (name -> column) may be passed in to be built only once.
    """

    __slots__ = ("names", "values", "_index")

    def __init__(self, names, values, index=None):
        self.names = tuple(names)
        self.values = values
        self._index = index if index is not None else {nm: q for q, nm in enumerate(self.names)}

    def __getitem__(self, name):
        return self.values[:, self._index[name]]

    def __iter__(self):
        return iter(self.names)

    def __len__(self):
        return len(self.names)


@dataclass
class BackendState:
    """What a backend returns after each step.

    Attributes
    ----------
    g : array, shape (N, 4, 4)
        Each agent's controlled frame in the shared NED frame.
    xi : array, shape (N, 6) or None
        Measured body twists of the controlled frames, if the backend has them;
        ``None`` lets parents pass on the commands they were given (kinematic).
    extras : mapping of str -> array, shape (N,)
        Backend-specific per-agent signals, recorded as extra CSV columns: a
        dict, or an :class:`ExtraColumns` (one array, recorded in one copy).
    """

    g: np.ndarray
    xi: np.ndarray | None = None
    extras: dict = field(default_factory=dict)


class Backend(Protocol):
    """The narrow interface every backend implements."""

    name: str

    def start(self, scenario, g0: np.ndarray) -> BackendState:
        """Start every agent at ``g0`` (N, 4, 4), NED; return the first state."""

    def step(self, commands: np.ndarray) -> BackendState:
        """Advance every agent by one control period ``dt`` under ``commands`` (N, 6), body ``(omega, v)``."""

    def close(self) -> None:
        """Release what the backend holds (FDMs, sockets); called once, also after a fault."""


@dataclass
class Recording:
    """Everything a run recorded, one row per control step that was reached.

    Arrays have a leading time dimension of length ``n_rows``.
    """

    backend: str
    ids: tuple
    root: int
    t: np.ndarray
    g: np.ndarray  # (T, N, 4, 4)
    cmd: np.ndarray  # (T, N, 6)
    active: np.ndarray  # (T, N)
    pos_err_m: np.ndarray  # (T, N)
    att_err_rad: np.ndarray  # (T, N)
    extras: dict  # name -> (T, N)
    status: str = "ok"  # ok | fault | interrupted
    message: str = ""
    fault_agent: str | None = None
    fault_time_s: float | None = None
    wall_s: float = 0.0
    info: dict = field(default_factory=dict)  # the backend's own facts about the run (its ``info``)
    streamed: int = 0  # steps handed to a streaming Recorder's sinks (the arrays are then empty)
    knowledge: object = None  # fwformation.sim.knowledge.Knowledge of a run with links or sensors (schedules, filters)

    @property
    def n_rows(self) -> int:
        """The number of recorded steps."""
        return len(self.t)

    def euler(self) -> np.ndarray:
        """(T, N, 3) roll, pitch, yaw of the controlled frames (rad)."""
        return R_to_euler(self.g[..., :3, :3])

    def relative_to_root(self) -> tuple[np.ndarray, np.ndarray]:
        """Each agent in the root's body frame: Euler angles (T, N, 3) and position (T, N, 3)."""
        h = se3_inv(self.g[:, self.root][:, None]) @ self.g
        return R_to_euler(h[..., :3, :3]), h[..., :3, 3]
