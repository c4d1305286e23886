"""The table of docs/results.md from the wall-push campaign's runs.csv: per wall distance and
force setpoint, over the contact stiffnesses, where contact is lost and how well the force held.

    acms campaign examples/campaign_wall_push.toml --out out/campaign-wall-push
    python examples/wall_push_table.py out/campaign-wall-push/runs.csv

A cell: the force's RMS error (N) over the hold (t >= 9 s while F_d > 0), the worst over the
stiffnesses, then "lost" when contact was never made or lost at some stiffness (the number of
stiffnesses where it was), "clip" when a tension was clipped, "div" when a run diverged.
"""

from __future__ import annotations

import ast
import csv
import sys
from collections import defaultdict

WALL_X = 0.45  # m, the wall's face in wall-push


def cell(rows) -> str:
    """One (distance, setpoint) cell over its runs (one per stiffness)."""
    done = [r for r in rows if r["status"] == "completed"]
    notes = []
    lost = sum(1 for r in done if float(r["contact_lost_s"] or 0.0) > 0.0)
    if lost:
        notes.append(f"lost {lost}/{len(rows)}")
    if any(float(r["tension_clip_time_s"] or 0.0) > 0.0 for r in done):
        notes.append("clip")
    if len(done) < len(rows):
        notes.append(f"div {len(rows) - len(done)}")
    worst = max((float(r["force_rms_error_n"]) for r in done if r["force_rms_error_n"]), default=float("nan"))
    return f"{worst:.3g}" + (f" ({', '.join(notes)})" if notes else "")


def table(path: str) -> str:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    cells = defaultdict(list)
    for r in rows:
        hold = ast.literal_eval(r["trajectory.x"])[2]
        force = ast.literal_eval(r["controller.options.setpoint"])[2][1]
        cells[(round(WALL_X - hold, 4), force)].append(r)
    distances = sorted({d for d, _ in cells})
    forces = sorted({f for _, f in cells})
    out = [
        "| wall distance d (m) | " + " | ".join(f"F_d = {f:g} N" for f in forces) + " |",
        "|---|" + "---|" * len(forces),
    ]
    for d in distances:
        out.append(f"| {d:g} | " + " | ".join(cell(cells[(d, f)]) for f in forces) + " |")
    return "\n".join(out)


if __name__ == "__main__":
    print(table(sys.argv[1] if len(sys.argv) > 1 else "out/campaign-wall-push-sweep/runs.csv"))
