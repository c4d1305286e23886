"""ruff's checks over the whole tree ([tool.ruff] in pyproject.toml): no unused import or
name, no undefined name, no syntax error."""
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_finds_nothing():
    ruff = Path(sys.executable).with_name("ruff")
    assert ruff.exists() or shutil.which("ruff"), "ruff is not installed (the test extra: pip install -e '.[test]')"
    r = subprocess.run([str(ruff if ruff.exists() else shutil.which("ruff")), "check", "--no-cache", "."], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
