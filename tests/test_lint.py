"""ruff over the whole tree ([tool.ruff] in pyproject.toml): its checks (no unused import or
name, no undefined name, no syntax error) and its formatter (every file as ``ruff format``
writes it)."""

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _ruff(*args: str) -> subprocess.CompletedProcess:
    ruff = Path(sys.executable).with_name("ruff")
    assert ruff.exists() or shutil.which("ruff"), "ruff is not installed (the test extra: pip install -e '.[test]')"
    return subprocess.run(
        [str(ruff if ruff.exists() else shutil.which("ruff")), *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_ruff_finds_nothing():
    r = _ruff("check", "--no-cache", ".")
    assert r.returncode == 0, r.stdout + r.stderr


def test_every_file_is_formatted():
    r = _ruff("format", "--check", "--no-cache", ".")
    assert r.returncode == 0, "run: ruff format .\n" + r.stdout + r.stderr
