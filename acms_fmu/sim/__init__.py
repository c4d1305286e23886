"""Simulation, the base that cosim, the bridge, the viewer and the studies run on: scenario files, the
in-process closed loop, the outputs (CSV, metrics JSON, plots). May import control, model, names and validation."""
