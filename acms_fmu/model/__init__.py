"""The physics: parameters, compiled kernels, kinematics, dynamics, actuation and the plant.

Pure: no I/O, no FMI, no sockets. Everything above (control, FMUs, co-simulation, the
bridge) is an adapter over these modules.
"""
