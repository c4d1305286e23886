"""The paper's section 6, reproduced: both flights nominal, with the controller's model
off (+20 % UAV mass, -20 % UAV inertia, +50 % arm mass), and that again without the
adaptation. Writes one output folder per run and a Markdown summary table.

With ``plant_modes`` (``acms reproduce --plant-modes 3``) every run is flown a second time
with the arm of the plant in that many curvature modes and its tendons through the disks
(the arm as built, issue #14), the controller unchanged (its model has one section): the
summary then shows each run's one-section and modal rows side by side."""

from __future__ import annotations

from pathlib import Path

from ..sim.output import COMPLETED, INTERRUPTED, write_json
from ..sim.scenario import load_scenario
from ..sim.simulate import simulate

UNCERTAIN = ["uncertainty.uav_mass_scale=1.2", "uncertainty.uav_inertia_scale=0.8", "uncertainty.arm_mass_scale=1.5"]
RUNS = {
    "nominal": [],
    "uncertain": UNCERTAIN,
    "uncertain-no-adaptation": UNCERTAIN + ["controller.adaptation=false"],
}
# what the paper reports (sec. 6): position error (m) per axis, attitude error
PAPER = {
    "helix": "about 0.1 m (x, y, z); attitude about 0",
    "infinity": "about 0.1 m (x), 0.2 m (y), 0 (z); attitude about 0",
}


def modal_plant_settings(modes: int) -> list[str]:
    """The ``--set`` assignments of the modal plant of ``reproduce(plant_modes=modes)``."""
    return [f"plant.arm.modes={modes}", 'plant.arm.routing="disks"']


def reproduce(
    out: Path,
    duration: float | None = None,
    progress: bool | None = None,
    params: str | Path | None = None,
    started=None,
    plant_modes: int | None = None,
) -> tuple[str, dict]:
    """Every run, then summary.md / summary.json; returns (table, results by run).
    ``plant_modes``: each run also with a plant of that many curvature modes (the module
    docstring), as NAME-Nmodes.

    An interrupted run (Ctrl-C, SIGTERM) ends the series: its partial outputs and the
    summary of the runs so far are written. A diverged run is recorded and the series goes on.
    """
    out = Path(out)
    results = {}
    plants = {"": []}
    if plant_modes is not None:
        plants[f"-{plant_modes}modes"] = modal_plant_settings(plant_modes)
    try:
        for scenario in ("helix", "infinity"):
            for run, sets in RUNS.items():
                for suffix, plant in plants.items():
                    sets_run = list(sets) + plant + ([f"duration={duration}"] if duration is not None else [])
                    sc = load_scenario(scenario, sets_run, params)
                    name = f"{scenario}-{run}{suffix}"
                    subtitle = ", ".join(s for s in sets_run if not s.startswith("duration=")) or "nominal model"
                    metrics, _ = simulate(
                        sc,
                        out / name,
                        progress=progress,
                        title=name,
                        subtitle=subtitle,
                        started=started and (lambda name=name: started(name)),
                    )
                    results[name] = metrics
                    if metrics.get("status") == INTERRUPTED:
                        return _summarize(out, results, plant_modes), results
        return _summarize(out, results, plant_modes), results
    except KeyboardInterrupt:  # between runs (writing outputs): keep the summary of those done
        _summarize(out, results, plant_modes)
        raise


def _summarize(out: Path, results: dict, plant_modes: int | None = None) -> str:
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "summary.json", results)
    table = summary_table(results, plant_modes)
    (out / "summary.md").write_text(table + "\n")
    return table


def _mm(v):
    return ", ".join(f"{x * 1e3:.3g}" for x in v)


def summary_table(results: dict, plant_modes: int | None = None) -> str:
    lines = [
        "| run | position RMS (mm) x, y, z | position max (mm) | attitude RMS (rad) | arm RMS q1, q2 (rad) "
        "| thrust (N) | tension (N) | tendons active | saturated (s) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    ended = []
    for name, m in results.items():
        if m.get("status", COMPLETED) != COMPLETED:
            ended.append(
                f"{name} {m['status']} at t = {m['time_reached_s']:g} s"
                + (f" ({m['reason']})" if m.get("reason") else "")
            )
            if "position_rms_m" not in m:
                continue
        active = ", ".join(str(i + 1) for i, a in enumerate(m["tendons_active"]) if a)
        lines.append(
            f"| {name} | {_mm(m['position_rms_m'])} | {_mm(m['position_max_m'])} | "
            f"{max(m['attitude_rms_rad']):.2g} | {m['arm_rms_rad'][0]:.2g}, {m['arm_rms_rad'][1]:.2g} | "
            f"{m['thrust_range_window_n'][0]:.2f} .. {m['thrust_range_window_n'][1]:.2f} | "
            f"{m['tension_range_window_n'][0]:.2f} .. {m['tension_range_window_n'][1]:.2f} | {active} | "
            f"{m['thrust_saturation_time_s']:.2f} |"
        )
    if ended:
        lines += ["", "Not completed: " + "; ".join(ended) + "."]
    lines.append("")
    lines.append(
        "Errors, ranges and active tendons are over t >= 5 s (after the transient); 'saturated' is "
        "the time the rotor allocation spent saturated, all of it in the initial transient."
    )
    if plant_modes is not None:
        lines.append("")
        lines.append(
            f"Rows NAME-{plant_modes}modes: the same run with the plant's arm in {plant_modes} curvature "
            "modes, tendons through the disks; the controller's model keeps one section (it measures the "
            "pose and mode 0, the arm's mean curvature times its length). q1, q2 are mode 0's. "
            "Time the tendon tensions spent clipped to their limits (s): "
            + ", ".join(
                f"{name} {m['tension_clip_time_s']:.1f}"
                for name, m in results.items()
                if name.endswith(f"-{plant_modes}modes") and "tension_clip_time_s" in m
            )
            + "."
        )
    lines.append("")
    lines.append("Paper (sec. 6): helix " + PAPER["helix"] + "; infinity " + PAPER["infinity"] + ".")
    return "\n".join(lines)
