"""Control: thrust and tendon allocation, the paper's adaptive sliding mode controller, the trajectories.
May import model, names and validation (no I/O, no FMI)."""
