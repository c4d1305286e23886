"""Packaging: builds the FMUs, the SSP, a user's controller FMU and the generated variable document.
May import cosim, viewer, sim, fmu, control, model, names and validation."""
