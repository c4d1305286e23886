"""Co-simulation: the fmpy-based master that steps the FMUs, and the SSP that describes the
system to other FMI tools."""
