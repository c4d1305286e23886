"""Simulation, the base that cosim, the bridge, the viewer and the studies run on: scenarios, the in-process loop, outputs.
May import control, model, names and validation."""
