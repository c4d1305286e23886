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
EXACT = ("window_s", "position_max_m", "attitude_max_rad", "arm_max_rad", "thrust_range_n", "thrust_range_window_n",
         "tension_range_n", "tension_range_window_n", "tendons_active", "thrust_saturation_time_s",
         "tension_clip_time_s")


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


def test_figures_of_a_long_run_are_decimated(monkeypatch):
    monkeypatch.setattr(Recorder, "FIGURE_ROWS", 100)
    rec = Recorder(8, memory_rows=64)
    rows = _rows(1001, len(rec.raw_names))
    rec.add_rows(rows)
    tab = rec.figure_table()
    stride = 11  # ceil(1001 / 100)
    expected = np.r_[rows[::stride, 0], rows[-1, 0]]
    assert np.array_equal(tab["t"], expected) and len(tab["t"]) <= 101
    assert np.array_equal(tab["x"], np.r_[rows[::stride, 1], rows[-1, 1]])
    short = Recorder(8, memory_rows=2000)
    short.add_rows(rows)
    assert np.array_equal(short.figure_table()["t"], rows[:, 0])  # in memory: every row


def test_spool_holds_memory_bounded():
    rec = Recorder(8, steps=10**8, memory_rows=256)
    block = _rows(100, len(rec.raw_names))
    for _ in range(30):
        rec.add_rows(block)
    assert rec.k == 3000 and rec._rows.capacity <= 256
    assert all(len(b) <= 256 for b in rec.raw_blocks())
