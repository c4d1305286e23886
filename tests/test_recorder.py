"""The recorder streams to disk (issue "Hostile inputs, round two", item 1): beyond
Recorder.MEMORY_ROWS rows go to a spool file, and the CSV, the metrics and the figures
read them back block by block: the same CSV and figures as a run held in memory, the same
metrics (to the last bits of the sums)."""

import json

import numpy as np
import pytest

from acms_fmu.sim.report import Recorder, compute_metrics
from acms_fmu.sim.scenario import load_scenario
from acms_fmu.sim.simulate import simulate

FIGURES = ("path3d.png", "states.png", "errors.png", "thrusts.png", "tensions.png")
EXACT = (
    "window_s",
    "position_max_m",
    "attitude_max_rad",
    "arm_max_rad",
    "thrust_range_n",
    "thrust_range_window_n",
    "tension_range_n",
    "tension_range_window_n",
    "tendons_active",
    "thrust_saturation_time_s",
    "tension_clip_time_s",
)


def _rows(n: int, width: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    rows = rng.normal(size=(n, width))
    rows[:, 0] = np.arange(n) * 0.01
    rows[:, -2:] = rng.integers(0, 2, size=(n, 2))  # the flags (one mode: the last two columns)
    return rows


def test_spooled_run_writes_what_the_in_memory_run_writes(tmp_path, monkeypatch):
    sc = load_scenario("helix", ["duration=3", "transient=1"])
    m_memory, _ = simulate(sc, tmp_path / "memory", progress=False)
    monkeypatch.setattr(Recorder, "MEMORY_ROWS", 7)  # 301 rows: 43 spooled blocks
    m_spooled, _ = simulate(sc, tmp_path / "spooled", progress=False)
    for name in ("timeseries.csv", "scenario.toml") + FIGURES:  # figures: 301 rows < FIGURE_ROWS, all drawn
        assert (tmp_path / "memory" / name).read_bytes() == (tmp_path / "spooled" / name).read_bytes(), name
    for key in EXACT:
        assert m_spooled[key] == m_memory[key], key
    for key in ("position_rms_m", "attitude_rms_rad", "arm_rms_rad"):
        assert m_spooled[key] == pytest.approx(m_memory[key], rel=1e-12, abs=0), key
    assert json.loads((tmp_path / "spooled" / "metrics.json").read_text())["status"] == "completed"


@pytest.mark.parametrize("transient", [0.5, 100.0])  # 100: longer than the run, the whole run is the window
def test_metrics_by_blocks(transient):
    rec = Recorder(8, memory_rows=64)
    rows = _rows(1000, len(rec.raw_names))
    rec.add_rows(rows[:500])
    for row in rows[500:]:
        rec.add_columns(row[0], [(slice(1, None), row[1:])])
    assert rec.spooled and rec.k == 1000 and rec._rows.n <= 64
    assert np.array_equal(rec.raw, rows) and np.array_equal(rec.last, rows[-1])
    whole = Recorder(8)
    whole.add_rows(rows)
    assert not whole.spooled
    for n, col in whole.table().items():
        assert np.array_equal(rec.table()[n], col), n
    by_blocks, at_once = (compute_metrics(r, transient, 0.01, 15.0, 1.0, 10.0) for r in (rec, whole))
    assert at_once == compute_metrics(whole.table(), transient, 0.01, 15.0, 1.0, 10.0)
    for key in EXACT:
        assert by_blocks[key] == at_once[key], key
    for key in ("position_rms_m", "attitude_rms_rad", "arm_rms_rad"):
        assert by_blocks[key] == pytest.approx(at_once[key], rel=1e-12, abs=0), key


def test_figures_of_a_long_run_show_its_envelope(monkeypatch):
    """A long run's figures: per bin of rows, each column's min and max (at the bin's
    first and last time), NaN only where a whole bin is; the 3-D path every k-th row."""
    monkeypatch.setattr(Recorder, "FIGURE_BINS", 100)
    monkeypatch.setattr(Recorder, "FIGURE_SAMPLES", 100)
    rec = Recorder(8, memory_rows=64)  # blocks of 64 rows: bins of 11 rows straddle them
    rows = _rows(1001, len(rec.raw_names))
    rows[0:11, 1] = np.nan  # a whole bin: a gap
    rows[11, 1] = np.nan  # one row of a bin: ignored
    rec.add_rows(rows)
    tab = rec.figure_table()
    n = 11  # rows a bin: ceil(1001 / 100)
    bins = [rows[i : i + n] for i in range(0, 1001, n)]
    assert len(tab["t"]) == 2 * len(bins) == 2 * 91
    assert np.array_equal(tab["t"], np.ravel([(b[0, 0], b[-1, 0]) for b in bins]))
    x = np.ravel(
        [(np.nanmin(b[:, 1]), np.nanmax(b[:, 1])) if np.isfinite(b[:, 1]).any() else (np.nan, np.nan) for b in bins]
    )
    assert np.array_equal(tab["x"], x, equal_nan=True) and np.isnan(tab["x"][:2]).all()
    assert np.array_equal(tab.samples["t"], rows[::n, 0])
    short = Recorder(8, memory_rows=64)
    short.add_rows(rows[:100])
    assert np.array_equal(short.figure_table()["t"], rows[:100, 0])  # at most FIGURE_SAMPLES rows: every row


def test_envelope_figures_of_a_long_run_are_drawn(tmp_path, monkeypatch):
    from acms_fmu.sim.figures import plot_all

    monkeypatch.setattr(Recorder, "FIGURE_SAMPLES", 1000)
    rec = Recorder(8, memory_rows=500)
    rec.add_rows(_rows(5000, len(rec.raw_names)))
    paths = plot_all(rec.figure_table(), tmp_path, "long", transient=1.0)
    assert [p.name for p in paths] == list(FIGURES) and all(p.stat().st_size > 10_000 for p in paths)


def test_spool_holds_memory_bounded():
    rec = Recorder(8, steps=10**8, memory_rows=256)
    block = _rows(100, len(rec.raw_names))
    for _ in range(30):
        rec.add_rows(block)
    assert rec.k == 3000 and rec._rows.capacity <= 256
    assert all(len(b) <= 256 for b in rec.raw_blocks())


def test_figures_drawn_apart_take_any_title(tmp_path):
    """The figures' child process gets the run's title and subtitle as they are: one that
    starts with "-" (a folder named so) is not taken for an option of its command line."""
    from acms_fmu.sim.report import draw_figures_apart

    rec = Recorder(8, memory_rows=64)
    rec.add_rows(_rows(200, len(rec.raw_names)))
    paths = draw_figures_apart(rec.figure_table(), tmp_path, "-x", 0.5, "--subtitle", limits={"thrusts": 15.0})
    assert [p.name for p in paths] == list(FIGURES) and all(p.stat().st_size > 10_000 for p in paths)
