"""The Python API: acms_fmu.run flies a scenario as acms simulate does, load_run reads a run's
folder; settings, parameters and controllers as Python values (issue #24)."""

import sys
from pathlib import Path

import pandas as pd
import pytest

import acms_fmu
from acms_fmu.cli import main
from acms_fmu.model.params import ACMSParams
from acms_fmu.validation import ParameterError

ROOT = Path(__file__).resolve().parents[1]
SHORT = 0.2  # s: the series' equality does not need a long flight


def test_run_gives_the_series_acms_simulate_writes(tmp_path, capsys):
    assert (
        main(
            [
                "simulate",
                "helix",
                "--duration",
                str(SHORT),
                "--set",
                "controller.adaptation=false",
                "--set",
                "plant.arm.length=0.55",
                "--out",
                str(tmp_path / "cli"),
                "--quiet",
                "--no-replay",
            ]
        )
        == 0
    )
    from_cli = acms_fmu.load_run(tmp_path / "cli")
    flown = acms_fmu.run(
        "helix", duration=SHORT, controller__adaptation=False, plant={"arm": {"length": 0.55}}, out=tmp_path / "py"
    )
    assert isinstance(flown.series, pd.DataFrame) and flown.completed
    pd.testing.assert_frame_equal(flown.series, from_cli.series, check_exact=True)
    pd.testing.assert_frame_equal(acms_fmu.load_run(tmp_path / "py").series, flown.series, check_exact=True)
    assert flown.metrics["position_rms_m"] == from_cli.metrics["position_rms_m"]
    assert flown.scenario == from_cli.scenario.split("\n", 1)[1]  # less the header comment line
    assert len(flown.series) == round(SHORT / 0.01) + 1 and flown.series.columns[0] == "t"
    # the same settings by dotted name, and the parameters as ACMSParams
    again = acms_fmu.run(
        "helix",
        duration=SHORT,
        settings={"controller.adaptation": False},
        plant=ACMSParams().replace(**{"arm.length": 0.55}),
    )
    pd.testing.assert_frame_equal(again.series, flown.series, check_exact=True)
    assert again.folder is None


def test_a_controller_as_a_class_or_an_instance(monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT))
    from examples.pd_controller import PDController

    by_class = acms_fmu.run("helix", duration=SHORT, controller=PDController)
    by_name = acms_fmu.run("helix", duration=SHORT, controller="examples.pd_controller:PDController")
    by_instance = acms_fmu.run("helix", duration=SHORT, controller=PDController(ACMSParams()))
    assert by_class.completed and by_class.metrics["controller"] == "examples.pd_controller:PDController"
    pd.testing.assert_frame_equal(by_class.series, by_name.series, check_exact=True)
    pd.testing.assert_frame_equal(by_class.series, by_instance.series, check_exact=True)
    ax = by_class.plot("e_x", "thrust_1")
    assert [line.get_label() for line in ax.get_lines()] == ["e_x", "thrust_1"]


def test_refusals_name_the_argument(tmp_path):
    with pytest.raises(ParameterError, match="plant = 42"):
        acms_fmu.run("helix", duration=SHORT, plant=42)

    def local():
        class Hidden:
            def __init__(self, nominal):
                pass

            def update(self, *args):
                pass

        return Hidden

    with pytest.raises(ParameterError, match="pass an instance"):
        acms_fmu.run("helix", duration=SHORT, controller=local())
    with pytest.raises(ParameterError, match="controller = 3"):
        acms_fmu.run("helix", duration=SHORT, controller=3)
    with pytest.raises(ParameterError, match="no_such_key"):
        acms_fmu.run("helix", duration=SHORT, no_such_key=1)
    first = acms_fmu.run("helix", duration=SHORT, out=tmp_path / "o")
    with pytest.raises(ParameterError, match="force=True"):
        acms_fmu.run("helix", duration=SHORT, out=tmp_path / "o")
    assert acms_fmu.load_run(tmp_path / "o").metrics == first.metrics
    with pytest.raises(FileNotFoundError, match="not a run's folder"):
        acms_fmu.load_run(tmp_path)
    with pytest.raises(ParameterError, match="no column 'nope'"):
        first.plot("nope")
    assert sys.modules["acms_fmu"].run is acms_fmu.sim.runs.run
