"""Packaging: builds the FMUs, the SSP, a user's controller FMU and the generated variable document.
May import cosim, sim, fmu, control, model and names (it sits above cosim); nothing below imports it."""
