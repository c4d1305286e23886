"""Scenarios and runs: scenario files, the in-process closed loop, the paper's reproduction,
and the outputs (CSV, metrics JSON, plots, replay)."""
