"""A seeded fuzz of the CLI's options and files: every scenario key, parameter and option
given hostile values, and hostile files: each ends in 0 or a one-line refusal (status 1 or
2), never a traceback or an internal error (hostile inputs, round two). ``acms scenario``
resolves a scenario as a run would (every check) without flying it, so hundreds of cases
take seconds; a few cases fly (``acms simulate`` for 0.05 s)."""

from __future__ import annotations

import random

import pytest

from acms_fmu import ACMSParams
from acms_fmu.cli import main
from acms_fmu.sim.scenario import KEYS

SEED, CASES, FLIGHTS = 2026, 400, 6
HOSTILE = [
    "nan",
    "inf",
    "-inf",
    "-1",
    "0",
    "1e308",
    "-1e308",
    "5e-324",
    "1e300",
    "2147483648",
    "9" * 30,
    "true",
    '""',
    '"x"',
    '"../../etc"',
    "[]",
    "[nan]",
    "[1, 2]",
    "[1, 2, 3]",
    "[[1]]",
    "{}",
    "{a = 1}",
    "1979-05-27",
    "1979-05-27T07:32:00Z",
    '"\\u0000"',
    "[" * 200 + "]" * 200,
    '"' + "a" * 5000 + '"',
]


def _keys() -> list[str]:
    keys = []
    for key, *_ in KEYS:
        keys += [
            k.strip()
            if k.strip().count(".") or k.strip() in ("name", "description", "duration", "step", "transient")
            else key
            for k in key.split(",")
        ]
    params = ACMSParams().to_dict()
    keys += [f"plant.{s}.{n}" for s, names in params.items() for n in names]
    return sorted(set(keys))


def _refused_in_one_line(capsys, argv) -> int:
    rc = main(argv)
    err = capsys.readouterr().err
    assert "Traceback" not in err and "internal error" not in err, (argv, err[-2000:])
    assert rc in (0, 1, 2), (argv, rc, err)
    if rc:
        assert len(err.strip().splitlines()) == 1, (argv, err)
    return rc


def test_scenario_keys_with_hostile_values(capsys):
    rng = random.Random(SEED)
    keys = _keys()
    assert len(keys) > 60  # every scenario key and parameter
    outcomes = {0: 0, 1: 0, 2: 0}
    for _ in range(CASES):
        sets = []
        for _ in range(rng.randint(1, 3)):
            sets += ["--set", f"{rng.choice(keys)}={rng.choice(HOSTILE)}"]
        outcomes[_refused_in_one_line(capsys, ["scenario", rng.choice(["helix", "infinity"]), *sets])] += 1
    assert outcomes[2] > CASES / 2  # most are refused, by name


def test_hostile_files_as_scenarios_and_parameters(capsys, tmp_path):
    rng = random.Random(SEED + 1)
    bodies = [
        "",
        "\x00\x01\x02",
        "\xff\xfe",
        "[plant]\n",
        "duration = ",
        "[[a]]\nb = 1",
        "a = 1\na = 2",
        "[uav]\nmass = nan",
        "[arm]\ndisk_count = 1e9",
        'plant = "/dev/zero"',
        "x" * 100_000,
    ]
    bodies += ["".join(rng.choice('[]{}=" \n.abc1e') for _ in range(rng.randint(1, 200))) for _ in range(40)]
    for i, body in enumerate(bodies):
        path = tmp_path / f"f{i}.toml"
        path.write_bytes(body.encode("utf-8", "surrogateescape") if isinstance(body, str) else body)
        _refused_in_one_line(capsys, ["scenario", str(path)])
        _refused_in_one_line(capsys, ["params", "--check", str(path)])
        _refused_in_one_line(capsys, ["scenario", "helix", "--params", str(path)])
    for path in ("/dev/zero", str(tmp_path), str(tmp_path / "missing.toml")):
        _refused_in_one_line(capsys, ["scenario", path])
        _refused_in_one_line(capsys, ["params", "--check", path])


@pytest.mark.parametrize("case", range(FLIGHTS))
def test_hostile_values_that_pass_the_checks_fly_or_stop_cleanly(capsys, tmp_path, case):
    # what the checks let through must run: completed, diverged (status 3) or refused in one
    # line (a duration of 1e300 s passed every check and crashed the compiled loop)
    rng = random.Random(SEED + 100 + case)
    keys = [k for k in _keys() if not k.startswith(("controller.class", "trajectory.class", "name"))]
    timing = ["duration", "step", "transient"]
    key = timing[case] if case < len(timing) else rng.choice(keys)
    values = list(HOSTILE)
    rng.shuffle(values)
    sets = ["--set", f"{key}={values[0]}"]
    for value in values:  # a value the scenario's checks accept, if there is one
        if main(["scenario", "helix", "--set", f"{key}={value}"]) == 0:
            sets = ["--set", f"{key}={value}"]
            break
    capsys.readouterr()
    short = [] if key in timing else ["--duration", "0.05"]
    rc = main(["simulate", "helix", *short, "--quiet", "--no-replay", "--out", str(tmp_path / "run"), *sets])
    err = capsys.readouterr().err
    assert "Traceback" not in err and "internal error" not in err, (sets, err[-2000:])
    assert rc in (0, 1, 2, 3), (sets, rc, err)
