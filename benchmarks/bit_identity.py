"""The results of this checkout against those of another revision, byte for byte.

    python benchmarks/bit_identity.py c3b6b87            # check the revision out into a temporary worktree
    python benchmarks/bit_identity.py /tmp/base          # a checkout of it kept (its numba cache warm)

Each case runs on both sides (as compare.py runs them: this checkout's virtual environment,
the other tree's ``acms_fmu`` first on PYTHONPATH) into its own directory; the time series
must be the same bytes (``cmp``) and metrics.json the same but for its wall-time entries. A
refactor of the compiled core (kernels, the plant step, the loops) shows here that the paper's
flights (the compiled loop, its dopri5 and modal forms), the Python loop over ``Plant``, a
refused step's message and the FMUs under the co-simulation master did not change.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from compare import REPO, base_env, other_checkout

MODAL = ["--set", "plant.arm.modes=3", "--set", "plant.arm.routing=disks"]
#: name -> acms arguments (the output directory follows)
CASES = {
    "helix": ["simulate", "helix"],
    "helix-dopri5": ["simulate", "helix", "--set", "duration=10", "--set", "integrator.method=dopri5"],
    "helix-modal": ["simulate", "helix", *MODAL],
    "helix-modal-rk4": ["simulate", "helix", "--set", "duration=5", "--set", "integrator.method=rk4", *MODAL],
    "helix-python-loop": [
        "simulate",
        "helix",
        "--set",
        "duration=5",
        "--set",
        "controller.class=examples.pd_controller:PDController",
    ],
    "helix-refused": ["simulate", "helix", "--set", "integrator.max_step=0.001", "--set", "integrator.max_substeps=5"],
    "helix-modal-refused": [
        "simulate",
        "helix",
        "--set",
        "integrator.max_step=0.001",
        "--set",
        "integrator.max_substeps=5",
        *MODAL,
    ],
    "cosim-helix": ["cosim", "helix", "--duration", "2", "--fmus", "{fmus}"],
    "cosim-helix-modal": ["cosim", "helix", "--duration", "2", "--fmus", "{fmus}", *MODAL],
}
WALL = ("wall_time_s", "realtime_factor")


def acms(tree: Path, env: dict, args: list[str]) -> int:
    """Run ``acms args`` in tree; its exit status (a run that diverges exits non-zero, its outputs written)."""
    r = subprocess.run(
        [sys.executable, "-c", f"from acms_fmu.cli import main; raise SystemExit(main({args!r}))"],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
        timeout=3600,
    )
    out = Path(args[args.index("--out") + 1])
    if r.returncode and (args[0] == "build-fmus" or not (out / "metrics.json").is_file()):
        raise RuntimeError(f"acms {' '.join(args)} in {tree} failed:\n{r.stdout[-2000:]}{r.stderr[-2000:]}")
    return r.returncode


def differences(a: Path, b: Path) -> list[str]:
    """What differs between the outputs of one case on the two sides."""
    found = []
    if (a / "timeseries.csv").read_bytes() != (b / "timeseries.csv").read_bytes():
        found.append("timeseries.csv")
    ma, mb = (json.loads((d / "metrics.json").read_text()) for d in (a, b))
    for key in sorted(set(ma) | set(mb)):
        if key not in WALL and ma.get(key) != mb.get(key):
            found.append(f"metrics.json {key}: {ma.get(key)!r} != {mb.get(key)!r}")
    return found


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("other", help="a revision of this repository, or the directory of a checkout of one")
    ap.add_argument("--only", nargs="+", choices=sorted(CASES), default=list(CASES), help="cases (default: all)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="acms_bits_") as tmp:
        tmp = Path(tmp)
        if Path(args.other).is_dir():
            sides = {
                "other": (Path(args.other).resolve(), base_env() | {"PYTHONPATH": str(Path(args.other).resolve())})
            }
            return check(args.only, sides | {"this": (REPO, base_env())}, tmp)
        with other_checkout(args.other, tmp) as side:
            return check(args.only, {"other": side, "this": (REPO, base_env())}, tmp)


def check(cases: list[str], sides: dict, tmp: Path) -> int:
    failed = 0
    for name, (tree, env) in sides.items():
        if any("{fmus}" in a for c in cases for a in CASES[c]):
            print(f"building the FMUs of {name} ({tree})", file=sys.stderr, flush=True)
            acms(tree, env, ["build-fmus", "--out", str(tmp / f"fmus-{name}")])
    for case in cases:
        outs, status = {}, {}
        for name, (tree, env) in sides.items():
            outs[name] = tmp / name / case
            argv = [a.format(fmus=tmp / f"fmus-{name}") for a in CASES[case]]
            print(f"{case}: {name}", file=sys.stderr, flush=True)
            status[name] = acms(tree, env, [*argv, "--out", str(outs[name]), "--quiet", "--no-replay"])
        found = differences(outs["other"], outs["this"])
        if status["other"] != status["this"]:
            found.append(f"exit status {status['other']} != {status['this']}")
        failed += bool(found)
        print(f"{case:22s} {'identical' if not found else 'DIFFERENT: ' + '; '.join(found)}", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
