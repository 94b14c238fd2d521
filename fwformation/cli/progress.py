"""The progress bar of the long commands (``run``, ``sweep``, and the benchmark tools): on standard error, off
when it is not a terminal."""

from __future__ import annotations

import sys


def progress_bar(total: int, mode: str = "auto", unit: str = "step"):
    """A ``tqdm`` bar of ``total`` units on standard error, or None: ``mode`` ``"off"``, or ``"auto"`` and standard
    error is not a terminal (a log file, CI). ``"on"`` draws it anyway."""
    if mode == "off" or (mode == "auto" and not sys.stderr.isatty()):
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit=unit, file=sys.stderr, leave=False, dynamic_ncols=True)
