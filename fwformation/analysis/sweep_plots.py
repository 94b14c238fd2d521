"""Figures of a sweep (PNG, matplotlib's Agg backend through :mod:`fwformation.analysis.plots`).

For each swept key (or for all runs when nothing is swept), two figures of the worst-follower RMS
position error (m) of the runs that ended ok:

* ``box_KEY.png``: a box plot per value of the key, labelled with how many of its runs are shown;
* ``cdf_KEY.png``: the empirical CDF per value (the fraction of *all* that value's runs, so a value
  whose runs failed never reaches 1).

Both use a log axis when the errors span more than a factor of 30. :mod:`fwformation.analysis.sweep`
groups the results (:func:`fwformation.analysis.sweep.write_outputs`); this module only draws them.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from fwformation.analysis.plots import _plt, _save

__all__ = ["plot_sweep", "slug"]

ERROR_LABEL = "worst-follower RMS position error (m)"


def slug(key: str) -> str:
    """A file-name part for a swept key: runs of anything but letters and digits become ``_`` (``key`` if none is left)."""
    return re.sub(r"[^A-Za-z0-9]+", "_", key).strip("_") or "key"


def plot_sweep(name: str, groups: list, out) -> list:
    """Write the box plot and the CDF of every group.

    Parameters
    ----------
    name : str
        The sweep's (scenario's) name, for the titles.
    groups : list of (key, series)
        ``key`` the swept key (``"all runs"`` for one group of every run); ``series`` a list of
        ``(value_text, errors_m, n_runs)``: a value of the key, the worst-follower RMS position
        errors (m) of its runs that ended ok (None for a run without one), and how many runs it had.
    out : path
        The sweep's directory; the figures are written there atomically.

    Returns
    -------
    list of str
        The file names written, in order (a group without any error is skipped).
    """
    plt = _plt()
    out = Path(out)
    names = []
    for key, series in groups:
        series = [(t, [x for x in xs if x is not None], n) for t, xs, n in series]
        allv = [x for _, xs, _ in series for x in xs]
        if not allv:
            continue
        logy = min(allv) > 0 and max(allv) / min(allv) > 30
        part = "all" if key == "all runs" else slug(key)
        names.append(_box(plt, name, key, series, logy, out / f"box_{part}.png"))
        names.append(_cdf(plt, name, key, series, logy, out / f"cdf_{part}.png"))
    return names


def _box(plt, name, key, series, logy, path) -> str:
    labels = [f"{t}\n({len(xs)}/{n} ok)" if len(xs) != n else f"{t}\n(n={n})" for t, xs, n in series]
    fig, ax = plt.subplots(figsize=(max(4.0, 1.2 * len(series) + 2), 4.2))
    present = [(lab, xs) for lab, (_, xs, _) in zip(labels, series) if xs]
    ax.boxplot([xs for _, xs in present], showfliers=True)
    ax.set_xticks(range(1, len(present) + 1), [lab for lab, _ in present])
    ax.set_xlabel(key)
    ax.set_ylabel(ERROR_LABEL)
    ax.set_title(f"{name}: {key}")
    if logy:
        ax.set_yscale("log")
    ax.grid(True, alpha=0.3)
    return _write(plt, fig, path)


def _cdf(plt, name, key, series, logy, path) -> str:
    fig, ax = plt.subplots(figsize=(6.0, 4.2))
    for t, xs, n in series:
        if not xs:
            continue
        xs = np.sort(xs)
        ax.step(np.concatenate([[xs[0]], xs]), np.concatenate([[0.0], np.arange(1, len(xs) + 1) / n]), where="post",
                label=f"{key}={t}" if key != "all runs" else f"{len(xs)} runs")
    ax.set_xlabel(ERROR_LABEL)
    ax.set_ylabel("fraction of runs")
    ax.set_ylim(0, 1.02)
    if logy:
        ax.set_xscale("log")
    ax.set_title(f"{name}: CDF by {key}")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    return _write(plt, fig, path)


def _write(plt, fig, path: Path) -> str:
    try:
        _save(fig, path)
    finally:
        plt.close(fig)
    return path.name
