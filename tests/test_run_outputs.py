"""A run's outputs are its own (issue "Hostile inputs, round two", item 2): a run into a
folder that holds an earlier run's files (``--force``) removes those first (a failed run
leaves no other run's figures or replay beside its CSV), never anything else, and each file
is written to a temporary name and renamed into place. And no run replaces an earlier one
unless told (issue #24): without ``--out`` it goes to a fresh folder beside it, and an
``--out`` that holds a run is refused without ``--force``."""

import json
import os
from pathlib import Path

import pytest

from acms_fmu.cli import main
from acms_fmu.sim.output import read_csv, replace_atomically
from acms_fmu.sim.figures import FIGURE_NAMES, figures
from acms_fmu.sim.report import RUN_OUTPUTS

FIGURES = [f"{n}.png" for n in FIGURE_NAMES]


def _user_file(out):
    (out / "notes.txt").write_text("mine")
    (out / "states.png.orig").write_text("mine too")  # a name that only resembles an output


def _user_files_kept(out):
    assert (out / "notes.txt").read_text() == "mine" and (out / "states.png.orig").read_text() == "mine too"
    assert not [p for p in out.iterdir() if p.name.startswith(".") and ".tmp" in p.name]  # no temporary left


def test_failed_simulate_leaves_no_earlier_outputs(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", "helix", "--out", str(out), "--quiet"]) == 0
    assert all((out / n).is_file() for n in FIGURES + ["replay.html", "timeseries.csv"])
    _user_file(out)
    assert (
        main(
            [
                "simulate",
                "helix",
                "--out",
                str(out),
                "--quiet",
                "--force",
                "--controller",
                "plugin_controllers:RaisingAtOnce",
            ]
        )
        == 3
    )
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "diverged" and m["time_reached_s"] == 0.0 and "ZeroDivisionError" in m["reason"]
    assert len(read_csv(out / "timeseries.csv")["t"]) == 0 and (out / "scenario.toml").is_file()
    assert not [n for n in FIGURES + ["replay.html"] if (out / n).exists()]  # the first run's are gone
    _user_files_kept(out)


def test_failed_cosim_leaves_no_earlier_replay(tmp_path, fmus, capsys):
    out = tmp_path / "run"
    assert main(["cosim", "helix", "--fmus", str(fmus), "--out", str(out), "--quiet", "--duration", "0.5"]) == 0
    assert (out / "replay.html").is_file()
    _user_file(out)
    diverging = [
        "--set",
        "step=0.1",
        "--set",
        "integrator.max_step=0.1",
        "--set",
        "plant.arm.stop_stiffness=0",
        "--duration",
        "20",
    ]
    assert main(["cosim", "helix", "--fmus", str(fmus), "--out", str(out), "--quiet", "--force"] + diverging) == 3
    assert json.loads((out / "metrics.json").read_text())["status"] == "diverged"
    assert not (out / "replay.html").exists() and all((out / n).is_file() for n in FIGURES)
    _user_files_kept(out)


def _files(folder):
    return {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in sorted(folder.iterdir())}


def test_a_second_simulate_does_not_touch_the_first_runs_files(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    run = ["simulate", "helix", "--duration", "0.2", "--quiet", "--no-replay"]
    assert main(run) == 0
    first = tmp_path / "out" / "helix"
    before = _files(first)
    assert {"timeseries.csv", "metrics.json", "scenario.toml", "states.png"} <= set(before)
    capsys.readouterr()
    assert main(run + ["--set", "controller.adaptation=false"]) == 0
    assert _files(first) == before
    second = tmp_path / "out" / "helix-2"
    assert set(_files(second)) == set(before)
    assert (
        f"out/helix holds an earlier run, kept; this run's outputs are in {Path('out/helix-2')}"
        in capsys.readouterr().out
    )
    # a folder named by --out that holds a run: refused, naming --force, nothing written
    assert main(run + ["--out", str(first)]) == 2
    assert "--force" in capsys.readouterr().err and _files(first) == before
    # (--force replaces it: test_failed_simulate_leaves_no_earlier_outputs)


def test_run_outputs_name_every_figure():
    import numpy as np
    from acms_fmu.sim.report import columns

    tab = {n: np.linspace(0.0, 1.0, 5) for n in columns(8)}
    assert tuple(figures(tab, "t")) == FIGURE_NAMES
    assert {"timeseries.csv", "metrics.json", "scenario.toml", "replay.html"} <= set(RUN_OUTPUTS)


def test_a_failed_write_keeps_the_old_file(tmp_path):
    path = tmp_path / "metrics.json"
    path.write_text("old")

    def half(tmp):
        tmp.write_text("half")
        raise OSError("disk full")

    with pytest.raises(OSError):
        replace_atomically(path, half)
    assert path.read_text() == "old" and os.listdir(tmp_path) == ["metrics.json"]
    replace_atomically(path, lambda tmp: tmp.write_text("new"))
    assert path.read_text() == "new" and os.listdir(tmp_path) == ["metrics.json"]


def test_thrust_and_tension_figures_draw_the_actuators_limits():
    import numpy as np
    from acms_fmu.sim.report import columns

    tab = {n: np.linspace(0.0, 1.0, 5) for n in columns(8)}
    drawn = figures(tab, "t", limits={"thrusts": 15.0, "tensions": 14.0})
    labels = {name: [line.get_label() for line in drawn[name].axes[0].get_lines()] for name in ("thrusts", "tensions")}
    assert "max_thrust 15 N" in labels["thrusts"] and "max_tension 14 N" in labels["tensions"]
    plain = figures(tab, "t")
    assert not [line for line in plain["thrusts"].axes[0].get_lines() if "max_" in line.get_label()]
