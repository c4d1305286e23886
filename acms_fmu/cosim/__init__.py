"""Co-simulation: the fmpy master that steps the FMUs, and the SSP that describes the system to other tools.
May import sim, fmu, control, model, names and validation."""
