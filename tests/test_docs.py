"""The documentation site (docs/, Sphinx + MyST) builds with warnings as errors.

Nitpicky: every cross-reference of the pages and of the docstrings the API reference is
generated from (autodoc) must resolve, and a page outside every table of contents, a broken
link between pages or malformed reStructuredText in a docstring fails the build. The same
command as ``make docs``, into a temporary folder.
"""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# about 35 s on the 2-core machine (autodoc imports every documented module)
pytestmark = pytest.mark.slow


def test_the_site_builds_with_warnings_as_errors(tmp_path):
    pytest.importorskip("sphinx", reason="the docs extra: pip install -e '.[docs]' (make install does)")
    pytest.importorskip("myst_parser", reason="the docs extra: pip install -e '.[docs]' (make install does)")
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "sphinx",
            "-W",
            "--keep-going",
            "-n",
            "-q",
            "-b",
            "html",
            "-d",
            str(tmp_path / "doctrees"),
            str(ROOT / "docs"),
            str(tmp_path / "html"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    index = (tmp_path / "html" / "index.html").read_text()
    assert "acms-fmu" in index
    # the API reference is there, generated from the docstrings
    api = (tmp_path / "html" / "api" / "model.html").read_text()
    assert "ACMSParams" in api and "mass_matrix" in api


def test_the_readme_is_short_and_its_python_example_runs():
    import re

    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 250
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(blocks) == 1
    namespace = {}
    exec(compile(blocks[0], "README.md", "exec"), namespace)
    assert namespace["plant"].time == 0.01


def test_the_readme_links_to_pages_that_exist():
    import re

    text = (ROOT / "README.md").read_text()
    targets = {t.split("#")[0] for t in re.findall(r"\]\(([^)\s]+)\)", text) if "://" not in t}
    missing = [t for t in sorted(targets) if not (ROOT / t).exists()]
    assert not missing, missing


def _generator():
    import importlib.util

    spec = importlib.util.spec_from_file_location("docs_generate", ROOT / "docs" / "generate.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_generated_tables_are_the_codes():
    generate = _generator()
    assert generate.stale() == [], "run python docs/generate.py"


def test_the_parameter_table_has_every_field_with_its_unit():
    import dataclasses

    from acms_fmu.model.params import ACMSParams

    text = (ROOT / "docs" / "parameters.md").read_text()
    params = ACMSParams()
    for section in dataclasses.fields(ACMSParams):
        for f in dataclasses.fields(getattr(params, section.name)):
            row = next((line for line in text.splitlines() if line.startswith(f"| `{section.name}.{f.name}` |")), None)
            assert row is not None, f"{section.name}.{f.name}"
            assert row.split(" | ")[1] == f.metadata["unit"], row
    # shown as a reader writes it, not as its last binary digit
    assert "| `uav.mass` | kg | 3.473 |" in text
