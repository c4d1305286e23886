"""Studies over many runs: the Dask campaigns with their report, and the paper's reproduction (``acms reproduce``).
May import cosim, viewer, sim, fmu, control, model, names and validation."""
