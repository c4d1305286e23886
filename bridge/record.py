"""The plant's truth as a link flies it, one CSV row per simulation step (``--record FILE``).

What an autopilot's own log cannot say: where the vehicle and the arm's tip really are.
Columns: ``time_s`` (the link's clock: the newest sensor message's time, s), the base's
position and velocity (world ENU, m and m/s), its attitude (quaternion w, x, y, z, ENU/FLU),
the tip's position (world ENU, m), the rotor thrusts and tendon tensions applied in that
step (N), and ``refused`` (1 while the plant is held after a refused step).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

ENU_AXES = ("x", "y", "z")
#: s of simulated time between flushes: a reader of the live file (a test, ``tail -f``) is
#: at most this far behind the plant (a killed bridge loses at most this much)
FLUSH_INTERVAL_S = 0.1


def columns(n_rotors: int) -> list[str]:
    """The CSV header for a vehicle with n_rotors rotors."""
    return (
        ["time_s"]
        + [f"position_{a}" for a in ENU_AXES]
        + [f"velocity_{a}" for a in ENU_AXES]
        + [f"quaternion_{c}" for c in "wxyz"]
        + [f"tip_{a}" for a in ENU_AXES]
        + [f"thrust_{i}" for i in range(1, n_rotors + 1)]
        + [f"tension_{i}" for i in (1, 2, 3)]
        + ["refused"]
    )


class StateRecorder:
    """Appends one row per step to a CSV file, flushed every ``FLUSH_INTERVAL_S`` of
    simulated time and when closed."""

    def __init__(self, path: Path, n_rotors: int):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = self.path.open("w", newline="")
        header = columns(n_rotors)
        csv.writer(self._file).writerow(header)
        # one format for the row (a per-value f-string costs more than the plant's step); "%.6g"
        # prints as format(v, ".6g") does, csv's row ends in "\r\n"
        self._row = "%.3f," + "%.6g," * (len(header) - 2) + "%d\r\n"
        self._flushed_s = -float("inf")

    def write(self, time_s: float, plant, thrusts, tensions) -> None:
        """One row: plant is the hosted plant (``plant_host.FMUPlant``) after its step."""
        values = np.concatenate([plant.position, plant.velocity, plant.quaternion, plant.tip, thrusts, tensions])
        self._file.write(self._row % (time_s, *values.tolist(), plant.refusal is not None))
        if time_s - self._flushed_s >= FLUSH_INTERVAL_S:
            self._file.flush()
            self._flushed_s = time_s

    def close(self) -> None:
        self._file.close()
