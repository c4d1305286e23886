"""Run outputs: CSV time series, metrics JSON, PNG plots and a terminal progress bar."""
from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path
from typing import Sequence

import numpy as np


def write_csv(path: Path, names: Sequence[str], rows: np.ndarray) -> Path:
    """CSV with a header row; one row per sample, full double precision."""
    rows = np.asarray(rows, dtype=float)
    if rows.ndim != 2 or rows.shape[1] != len(names):
        raise ValueError(f"{rows.shape} rows do not match {len(names)} column names")
    np.savetxt(path, rows, delimiter=",", header=",".join(names), comments="", fmt="%.17g")
    return path


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """Columns of a CSV written by :func:`write_csv`, by name."""
    data = np.genfromtxt(path, delimiter=",", names=True)
    return {n: np.asarray(data[n]) for n in data.dtype.names}


def write_json(path: Path, data: dict) -> Path:
    path.write_text(json.dumps(data, indent=2, default=_jsonable) + "\n")
    return path


def _jsonable(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    raise TypeError(type(v).__name__)


class Progress:
    """A one-line progress bar on stderr when it is a terminal (or when forced)."""

    def __init__(self, total: float, label: str = "", enabled: bool | None = None, width: int = 30):
        self.total = total
        self.label = label
        self.width = width
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self._start = time.perf_counter()
        self._last = -1.0

    def update(self, done: float) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self._last < 0.1 and done < self.total:
            return
        self._last = now
        frac = min(max(done / self.total, 0.0), 1.0) if self.total > 0 else 1.0
        bar = "#" * int(frac * self.width)
        elapsed = now - self._start
        rate = done / elapsed if elapsed > 0 else math.inf
        sys.stderr.write(f"\r{self.label} [{bar:<{self.width}}] {100 * frac:5.1f}%  "
                         f"{done:.2f}/{self.total:.2f} s sim  x{rate:.0f} real time")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            self.update(self.total)
            sys.stderr.write("\n")
            sys.stderr.flush()


def new_figure(**kwargs):
    """A matplotlib Figure that renders off-screen (no display, no pyplot state)."""
    from matplotlib.figure import Figure
    return Figure(**kwargs)


def save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=110, bbox_inches="tight")
    return path
