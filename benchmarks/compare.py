"""The benchmarks of this checkout beside those of another revision, in one run.

    python benchmarks/compare.py 9ea341e                 # every benchmark, 2 rounds each
    python benchmarks/compare.py HEAD~3 --only model cosim --rounds 3

The other revision is checked out into a temporary git worktree and run from there with
this checkout's virtual environment (PYTHONPATH first, so its own ``acms_fmu`` is the one
imported); each side builds its own FMUs. The benchmarks run alternately (other, this,
other, this, ...) so that both see the same machine. For every output line both sides
print alike (the same text once the numbers are taken out), each number of this checkout
is shown as this/other = ratio (the best round of each: the smallest value on a line that
measures a time, the largest otherwise; numbers equal on both sides are left out): below
1 on a time is faster, above 1 on a rate.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BENCHMARKS = {
    "model": ["bench_model.py", "--quick"],
    "cosim": ["bench_cosim.py", "--fmus", "{fmus}", "--repeat", "3"],
    "bridge": ["bench_bridge.py", "--fmu", "{fmus}/ACMSPlant.fmu", "--repeat", "3"],
    "startup": ["bench_startup.py", "--fmus", "{fmus}"],
}
NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?")
#: a number followed by one of these is a time (best = smallest); any other number is best largest
TIME_UNIT = re.compile(r"\s*(us|µs|ms|ns|s)\b")


@contextlib.contextmanager
def other_checkout(revision: str, tmp: Path):
    """(tree, environment) of ``revision`` checked out into tmp/other, removed on exit; it runs
    with this checkout's virtual environment, its own ``acms_fmu`` first on PYTHONPATH."""
    other = tmp / "other"
    subprocess.run(
        ["git", "worktree", "add", "--detach", str(other), revision], cwd=REPO, check=True, capture_output=True
    )
    if (other / "bridge").is_dir() and not (other / "acms_fmu" / "bridge").exists():
        # acms_fmu.bridge lives in the top-level bridge/ (the install maps it); from PYTHONPATH
        # the editable install's mapping would import this checkout's bridge instead
        (other / "acms_fmu" / "bridge").symlink_to(other / "bridge", target_is_directory=True)
    try:
        yield other, base_env() | {"PYTHONPATH": str(other)}
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", str(other)], cwd=REPO, capture_output=True)


def base_env() -> dict:
    """This process's environment without PYTHONPATH (this checkout's editable install)."""
    return {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}


def run(tree: Path, env: dict, args: list[str], timeout: float) -> str:
    r = subprocess.run([sys.executable, *args], cwd=tree, env=env, capture_output=True, text=True, timeout=timeout)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(args)} in {tree} failed:\n{r.stdout[-2000:]}{r.stderr[-2000:]}")
    return r.stdout


def parse(text: str) -> dict[str, list[tuple[float, bool]]]:
    """{line with its numbers as '#': [(number, whether it is a time)]} for the lines that
    hold numbers."""
    out = {}
    for line in text.splitlines():
        values = [(float(m.group()), bool(TIME_UNIT.match(line, m.end()))) for m in NUMBER.finditer(line)]
        if values:
            out.setdefault(NUMBER.sub("#", line).strip(), values)
    return out


def best(rounds: list[dict], key: str) -> list[float]:
    """Per number of the line, the best over the rounds (smallest time, largest otherwise)."""
    columns = zip(*[r[key] for r in rounds if key in r and len(r[key]) == len(rounds[0][key])])
    return [(min if c[0][1] else max)(v for v, _ in c) for c in columns]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("revision", help="the other revision (a commit, tag or branch of this repository)")
    ap.add_argument(
        "--only",
        nargs="+",
        choices=sorted(BENCHMARKS),
        default=sorted(BENCHMARKS),
        help="benchmarks to run (default: all)",
    )
    ap.add_argument("--rounds", type=int, default=2, help="alternating rounds per benchmark (default: %(default)s)")
    args = ap.parse_args()
    with (
        tempfile.TemporaryDirectory(prefix="acms_compare_") as tmp,
        other_checkout(args.revision, Path(tmp)) as (other, other_env),
    ):
        sides = {
            "other": (other, other_env, Path(tmp) / "fmus-other"),
            "this": (REPO, base_env(), Path(tmp) / "fmus-this"),
        }
        for name, (tree, env, fmus) in sides.items():
            print(f"building the FMUs of {name} ({tree})", file=sys.stderr, flush=True)
            run(
                tree,
                env,
                [
                    "-c",
                    f"from acms_fmu.cli import main; raise SystemExit(main(['build-fmus', '--out', {str(fmus)!r}]))",
                ],
                900,
            )
        for bench in args.only:
            outputs: dict[str, list] = {"other": [], "this": []}
            for k in range(args.rounds):
                for name, (tree, env, fmus) in sides.items():
                    print(f"{bench}: round {k + 1}, {name}", file=sys.stderr, flush=True)
                    cmd = [a.format(fmus=fmus) for a in BENCHMARKS[bench]]
                    outputs[name].append(parse(run(tree, env, [f"benchmarks/{cmd[0]}", *cmd[1:]], 1800)))
            print(f"\n== {bench} ({args.rounds} rounds each; this / {args.revision})")
            for key in outputs["this"][0]:
                if key not in outputs["other"][0]:
                    continue
                new, old = best(outputs["this"], key), best(outputs["other"], key)
                changed = [(n, o) for n, o in zip(new, old) if n != o]  # the line's constants drop out
                if changed:
                    shown = ", ".join(f"{n:g}/{o:g} = {n / o:.3f}" if o else f"{n:g}/0" for n, o in changed)
                    print(f"  {key[:80]:80s}  {shown}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
