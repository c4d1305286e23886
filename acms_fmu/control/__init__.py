"""Control: thrust and tendon allocation, the paper's adaptive sliding mode controller and
the reference trajectories (over ``acms_fmu.model``; no I/O, no FMI)."""
