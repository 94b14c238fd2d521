"""Every error fwformation raises on purpose, under one base class, and the exit code each maps to.

Two families, and the CLI's exit code follows the family (``docs/cli.md`` has the table):

* :class:`InputError` (a :class:`ValueError`): the user's input is wrong: a scenario, an airframe,
  an expression, the DAG, a MAVLink flag, a sweep argument. One line, exit code 2.
* :class:`SimulationFault` (a :class:`RuntimeError`): something happened during a run (an aircraft
  stalled, a vehicle was lost, the state went NaN). The run ends with every row recorded so far; exit
  code 3.

Anything else that escapes is a bug: exit code 4, "internal failure".
"""

from __future__ import annotations

__all__ = [
    "FwformationError", "InputError", "ScenarioError", "ExpressionError", "TopologyError",
    "AirframeError", "MavlinkError", "SweepError", "SimulationFault", "InputFileError", "YamlLimitError",
    "OutputDirBusy", "OutputError", "OutputFull",
    "EXIT_OK", "EXIT_INFEASIBLE", "EXIT_INPUT", "EXIT_FAULT", "EXIT_INTERNAL", "EXIT_SIGINT", "EXIT_SIGTERM",
    "EXIT_SIGPIPE",
]

#: exit codes of every command (``fwformation run|check|sweep|vehicle``)
EXIT_OK = 0
EXIT_INFEASIBLE = 1  # ``check`` only: the scenario is not feasible
EXIT_INPUT = 2  # invalid input: one line ``error: FILE: key: what is wrong``
EXIT_FAULT = 3  # a fault during a run; the outputs up to then are written
EXIT_INTERNAL = 4  # an unexpected internal failure (a bug)
EXIT_SIGINT = 130  # interrupted by Ctrl-C (SIGINT); the outputs up to then are written
EXIT_SIGTERM = 143  # terminated (SIGTERM); likewise
EXIT_SIGPIPE = 141  # the standard output's reader went away (``fwformation check ... | head``); nothing more printed


class FwformationError(Exception):
    """The base of every error fwformation raises on purpose."""

    exit_code = EXIT_INTERNAL


class InputError(FwformationError, ValueError):
    """Invalid input: reported as one line, exit code 2."""

    exit_code = EXIT_INPUT


def _clip(text: str, limit: int) -> str:
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


class ScenarioError(InputError):
    """Invalid scenario input: ``FILE: path.to.key: message (line N)`` (the message cut to 400 characters)."""

    def __init__(self, file: str, path: str, message: str, line: int | None = None):
        message = _clip(str(message), 400)
        self.file, self.path, self.message, self.line = file, path, message, line
        where = f" (line {line})" if line else ""
        key = f"{path}: " if path else ""
        super().__init__(f"{file}: {key}{message}{where}")


class ExpressionError(InputError):
    """An expression that is not arithmetic in ``t``."""


class TopologyError(InputError):
    """A DAG that cannot be built; ``path`` names the offending scenario key."""

    def __init__(self, path: str, message: str):
        super().__init__(f"{path}: {message}")
        self.path = path
        self.message = message


class AirframeError(InputError):
    """An airframe that cannot be found, read or trimmed."""


class MavlinkError(InputError):
    """A MAVLink input or connection problem: one line, exit 2 at the CLI."""


class SweepError(InputError):
    """A problem with the sweep's own arguments (``--set`` syntax and the like): one line, exit 2."""


class InputFileError(InputError):
    """An input file that is not read: missing, not a regular file (a FIFO, a device), too large, not UTF-8."""


class YamlLimitError(InputError):
    """A YAML document beyond the loader's bounds (aliases, nesting, integer size); ``line`` where known."""

    def __init__(self, message: str, line: int | None = None):
        super().__init__(message)
        self.message, self.line = message, line


class OutputDirBusy(InputError):
    """The output directory is locked by another running fwformation (its pid in the message): exit code 2."""


class OutputError(FwformationError, OSError):
    """An output file that cannot be written; ``path`` which, ``reason`` why. During a run it ends the run
    as a fault (exit code 3), the rows written so far kept."""

    exit_code = EXIT_FAULT

    def __init__(self, path, reason: str):
        super().__init__(f"{path}: {reason}")
        self.path, self.reason = str(path), reason


class OutputFull(OutputError):
    """The disk (or the quota) is full. ``written``: the bytes of the failed append that stay in the file;
    ``rows``: the steps of the failed chunk the file holds (set by the sink that knows its rows)."""

    def __init__(self, path, reason: str, written: int = 0):
        super().__init__(path, reason)
        self.written = written
        self.rows = 0


class SimulationFault(FwformationError, RuntimeError):
    """A fault during a run: ends it cleanly; ``agent`` names who, when known. Exit code 3."""

    exit_code = EXIT_FAULT

    def __init__(self, message: str, agent: str | None = None):
        super().__init__(message)
        self.agent = agent
