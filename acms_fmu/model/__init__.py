"""The physics: parameters, compiled kernels, kinematics, dynamics, actuation and the plant (pure: no I/O, no FMI).
May import names and validation only; everything above (control, FMUs, co-simulation, the bridge) adapts it."""
