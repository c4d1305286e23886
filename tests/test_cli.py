import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from acms_fmu.cli import main
from acms_fmu.sim.output import read_csv


def test_help_lists_commands_with_examples(capsys):
    try:
        main(["--help"])
    except SystemExit as e:
        assert e.code == 0
    out = capsys.readouterr().out
    assert "demo" in out and "params" in out and "examples:" in out


def test_demo_writes_outputs(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--duration", "1.0"]) == 0
    printed = capsys.readouterr().out
    assert str(tmp_path / "timeseries.csv") in printed
    cols = read_csv(tmp_path / "timeseries.csv")
    assert len(cols["t"]) == 101 and cols["t"][-1] == 1.0
    # tendon 1 pulled from 0.5 s bends the arm toward +X_q; before, the arm hangs straight
    assert cols["q1"][-1] > 0.1 and np.all(cols["q1"][cols["t"] < 0.5] < 1e-9)
    assert np.all(cols["q2"][cols["t"] < 0.5] == 0.0)
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["duration_s"] == 1.0 and m["realtime_factor"] > 0
    png = (tmp_path / "openloop.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20000


def test_params_round_trip_and_bad_file(tmp_path, capsys):
    path = tmp_path / "p.toml"
    assert main(["params", "--write", str(path)]) == 0
    assert main(["params", "--check", str(path)]) == 0
    from acms_fmu.model.params import ACMSParams

    text = path.read_text()
    # the defaults to the 12 significant digits printed (3.2 + 3 * 0.091 reads 3.473, not
    # 3.4730000000000003); integers, booleans and text exact
    read, defaults = ACMSParams.from_toml(path).to_dict(), ACMSParams().to_dict()
    assert read.keys() == defaults.keys()
    for section, values in defaults.items():
        for key, value in values.items():
            if isinstance(value, float) or (isinstance(value, list) and value and isinstance(value[0], float)):
                assert read[section][key] == pytest.approx(value, rel=5e-12, abs=0), f"{section}.{key}"
            else:
                assert read[section][key] == value, f"{section}.{key}"
    assert "\nmass = 3.473\n" in text
    assert not re.search(r"\d{13}", text), "a number printed with more than 12 digits"
    # every value under its unit and meaning (a count has no unit)
    assert "# kg: UAV mass without the arm\nmass = " in text and "\n# N: maximum thrust per rotor\n" in text
    assert "\n# number of rotors" in text
    path.write_text(re.sub(r"^count = 8$", "count = 2", text, count=1, flags=re.M))
    assert main(["params", "--check", str(path)]) == 2
    assert "rotors.count = 2" in capsys.readouterr().err


def test_console_script_runs():
    r = subprocess.run([sys.executable, "-m", "acms_fmu.cli", "params"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "[arm]" in r.stdout


def test_bridge_options_are_validated(capsys):
    assert main(["bridge", "px4", "--tendon-channels", "8,9", "--fmu", "/nonexistent/x.fmu"]) == 2
    assert "--tendon-channels" in capsys.readouterr().err
    assert main(["bridge", "gcs", "--tendon-channels", "1,9,10", "--fmu", "/nonexistent/x.fmu"]) == 1
    assert "tendon channels" in capsys.readouterr().err


def test_parser_builds_without_heavy_imports():
    """Each layer registers its commands without loading numba, fmpy, pythonfmu or
    pymavlink (they load in the handlers); the scenario keys still reach the help."""
    code = (
        "import sys; from acms_fmu.cli import build_parser; p = build_parser(); "
        "print(sorted(m for m in ('numba', 'fmpy', 'pythonfmu', 'pymavlink', 'acms_fmu.sim.scenario') "
        "if m in sys.modules))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == "[]", r.stdout + r.stderr
    r = subprocess.run(
        [sys.executable, "-m", "acms_fmu.cli", "scenario", "--help"], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0 and "scenario file keys" in r.stdout and "uncertainty.uav_mass_scale" in r.stdout


def test_import_acms_fmu_loads_nothing_heavy_until_a_name_is_used():
    code = (
        "import sys, acms_fmu; before = 'numba' in sys.modules; acms_fmu.ACMSModel; "
        "print(before, 'numba' in sys.modules)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.split() == ["False", "True"], r.stdout + r.stderr


def test_a_bug_is_one_line_with_its_traceback_in_a_file_and_debug_prints_it(monkeypatch, capsys):
    # a failure that is not a user's error (here injected into acms params) used to end in a
    # bare traceback, or (a RuntimeError) escape main
    import re

    import acms_fmu.cli.sim as commands

    def broken(*args, **kwargs):
        raise KeyError("a bug")

    monkeypatch.setattr(commands, "write_or_print", broken)
    assert main(["params"]) == 70
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "internal error: KeyError: 'a bug'" in err[0] and "--debug" in err[0], err
    log = Path(re.search(r"the traceback is in (\S+);", err[0]).group(1))
    try:
        text = log.read_text()
        assert "Traceback (most recent call last)" in text and "KeyError: 'a bug'" in text and "acms params" in text
    finally:
        log.unlink()
    with pytest.raises(KeyError, match="a bug"):
        main(["--debug", "params"])


def test_a_run_shorter_than_its_transient_says_its_metrics_include_it(tmp_path, capsys):
    assert (
        main(["simulate", "helix", "--duration", "0.2", "--out", str(tmp_path / "short"), "--quiet", "--no-replay"])
        == 0
    )
    assert "not longer than its 5 s transient: these metrics are over the whole run" in capsys.readouterr().out
    assert (
        main(
            [
                "simulate",
                "helix",
                "--duration",
                "0.2",
                "--set",
                "transient=0.1",
                "--out",
                str(tmp_path / "ok"),
                "--quiet",
                "--no-replay",
            ]
        )
        == 0
    )
    assert "transient" not in capsys.readouterr().out
    from acms_fmu.cli.sim import transient_note  # acms cosim and autopilot print the same note

    assert "not longer than its 5 s transient" in transient_note(2.0, 5.0) and transient_note(2.0, 1.0) == ""


def test_real_time_factors_below_one_are_not_shown_as_zero():
    from acms_fmu.cli.sim import realtime_factor

    assert [realtime_factor(v) for v in (508.3, 12.0, 0.4, 0.0123, None)] == ["508", "12", "0.4", "0.012", "unmeasured"]


def test_reproduce_never_writes_over_an_earlier_series(tmp_path, monkeypatch, capsys):
    from acms_fmu.sim.output import earlier_series, run_folder

    series = tmp_path / "out" / "reproduce"
    (series / "helix-nominal").mkdir(parents=True)
    (series / "helix-nominal" / "metrics.json").write_text("{}")
    # --out an earlier series: refused before any run, naming the folder and --force, nothing touched
    assert main(["reproduce", "--out", str(series), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert str(series) in err and "--force" in err and "helix-nominal/metrics.json" in err
    assert sorted(p.name for p in series.iterdir()) == ["helix-nominal"]
    # no --out: a fresh folder beside it
    monkeypatch.chdir(tmp_path)
    assert run_folder(None, "out/reproduce", earlier=earlier_series)[0] == Path("out/reproduce-2")
    (series / "helix-nominal" / "metrics.json").unlink()
    (series / "summary.json").write_text("{}")
    assert run_folder(None, "out/reproduce", earlier=earlier_series)[0] == Path("out/reproduce-2")
    assert run_folder(str(series), "out/reproduce", True, earlier=earlier_series)[0] == series
