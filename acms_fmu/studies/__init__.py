"""Studies over many runs: the Dask campaigns with their report, and the paper's reproduction (``acms reproduce``).
May import packaging (a campaign in FMU mode builds its runs' controller FMUs), cosim, viewer, sim, fmu, control,
model, names and validation."""
