"""The one TOML writer (acms_fmu.model.toml_format.dumps): what it writes, tomllib reads back as the
same data; what TOML cannot hold is refused by key; a scenario whose text has newlines and
control characters is recorded as a scenario.toml that loads and flies again."""

from __future__ import annotations

import datetime as dt
import math
import subprocess
import sys
import tomllib

import pytest
from hypothesis import given, settings, strategies as st

from acms_fmu.model import toml_format
from acms_fmu.sim.scenario import load_scenario

# any Unicode text TOML can hold: everything but lone surrogates
TEXT = st.text(st.characters(exclude_categories=("Cs",)), max_size=40)
SCALARS = st.one_of(
    TEXT,
    st.booleans(),
    st.integers(-(2**63), 2**63 - 1),
    st.floats(allow_nan=False),
    st.datetimes(),
    st.dates(),
    st.times(),
)
VALUES = st.recursive(SCALARS, lambda inner: st.lists(inner, max_size=4), max_leaves=8)
TABLES = st.recursive(
    st.dictionaries(TEXT, VALUES, max_size=4),
    lambda inner: st.dictionaries(TEXT, st.one_of(VALUES, inner), max_size=4),
    max_leaves=12,
)


@settings(max_examples=300)
@given(TABLES)
def test_any_nested_table_round_trips(data):
    assert tomllib.loads(toml_format.dumps(data)) == data


@settings(max_examples=300)
@given(TEXT)
def test_any_string_round_trips_as_a_key_and_as_a_value(text):
    data = {text: text, "table": {text: [text]}}
    assert tomllib.loads(toml_format.dumps(data)) == data


def test_what_tomllib_reads_as_inline_tables_and_specials_round_trips():
    data = {
        "a": [{"x": 1, "y b": [2.5, "z"]}],
        "n": {"inf": math.inf, "ninf": -math.inf, "tiny": 5e-324},
        "when": dt.datetime(2026, 12, 22, 3, 45, 0, 123456, tzinfo=dt.timezone.utc),
    }
    assert tomllib.loads(toml_format.dumps(data)) == data
    assert math.isnan(tomllib.loads(toml_format.dumps({"v": math.nan}))["v"])


@pytest.mark.parametrize(
    "value, message",
    [
        (2**63, "outside TOML's 64-bit range"),
        (-(2**63) - 1, "outside TOML's 64-bit range"),
        ("a\ud800b", "not valid Unicode"),
        (None, "cannot write NoneType"),
        ({1, 2}, "cannot write set"),
        ([1, object()], "cannot write object"),
    ],
)
def test_what_toml_cannot_hold_is_refused_by_key(value, message):
    with pytest.raises((TypeError, ValueError), match=message) as err:
        toml_format.dumps({"controller": {"gain": value}})
    assert "controller.gain" in str(err.value)


def test_a_description_with_newlines_and_control_characters_records_and_flies_again(tmp_path):
    # before the one writer, this description gave a scenario.toml that was not TOML: the run
    # could be neither flown again nor viewed
    text = 'line one\nline "two"\ttab \x01\x7f \\ end'
    first, again = tmp_path / "first", tmp_path / "again"
    sets = ["--set", "duration=0.05", "--set", f"description={toml_format.toml_string(text)}"]
    for scenario, out in (("helix", first), (str(first / "scenario.toml"), again)):
        r = subprocess.run(
            [sys.executable, "-m", "acms_fmu.cli", "simulate", scenario, *sets, "--out", str(out)],
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert r.returncode == 0, r.stderr[-2000:]
        assert load_scenario(str(out / "scenario.toml"), [], None).description == text
    assert (again / "timeseries.csv").read_text() == (first / "timeseries.csv").read_text()
