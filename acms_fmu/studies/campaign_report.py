"""A campaign's summary beside its table: ``summary.md`` (percentiles 50, 90, 99 and max of
each error metric, over all runs and per level of each grid factor) and PNG figures:
histogram and empirical CDF per metric, each metric against each factor, and a heat map
of the median per cell when the grid has two factors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..model import toml_format
from ..sim.output import new_figure, save
from ..validation import is_number

PERCENTILES = (50, 90, 99)
#: (column, label with unit) of the metrics summarised
METRICS = [
    ("position_rms_norm_m", "position RMS error (m)"),
    ("position_max_norm_m", "position max error (m)"),
    ("attitude_rms_norm_rad", "attitude RMS error (rad)"),
    ("arm_rms_norm_rad", "arm RMS error (rad)"),
    ("thrust_saturation_time_s", "thrust saturation time (s)"),
]
#: levels up to which a factor's values are groups (colours, per-level percentiles)
MAX_LEVELS = 6


def _values(rows: list[dict], key: str) -> np.ndarray:
    return np.array([r[key] if is_number(r.get(key)) else np.nan for r in rows], dtype=float)


def _label(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    return f"{v:g}" if is_number(v) else str(v)


def _same(a, b) -> bool:
    """Equal and of one type (True is not 1)."""
    return a == b and type(a) is type(b)


def _ordered(levels: list) -> list:
    """Numeric levels ascending, others as they came."""
    return sorted(levels) if all(is_number(v) for v in levels) else levels


def _levels(rows: list[dict], key: str) -> list:
    out: list = []
    for r in rows:
        v = r.get(key)
        if not any(_same(v, w) for w in out):
            out.append(v)
    return out


def _counts(rows: list[dict]) -> str:
    """ "N runs: a completed, b diverged"."""
    by_status: dict[str, int] = {}
    for r in rows:
        by_status[str(r.get("status"))] = by_status.get(str(r.get("status")), 0) + 1
    return f"{len(rows)} runs: " + ", ".join(f"{n} {s}" for s, n in sorted(by_status.items()))


def percentile_table(rows: list[dict]) -> list[str]:
    lines = ["| metric | runs | p50 | p90 | p99 | max |", "|---|---|---|---|---|---|"]
    for col, label in METRICS:
        v = _values(rows, col)
        v = v[np.isfinite(v)]
        if not v.size:
            continue
        p = [np.percentile(v, q) for q in PERCENTILES]
        lines.append(f"| {label} | {v.size} | " + " | ".join(f"{x:.4g}" for x in (*p, v.max())) + " |")
    return lines


def write_report(out_dir: Path, rows: list[dict], spec, figures: bool = True) -> list[Path]:
    """summary.md and (with ``figures``) the figures in out_dir; returns their paths."""
    out_dir = Path(out_dir)
    completed = [r for r in rows if r.get("status") == "completed"]
    grid = [f.key for f in spec.factors if f.grid]
    factors = [f.key for f in spec.factors]
    lines = [f"# Campaign {spec.name}", ""]
    if spec.description:
        lines += [spec.description, ""]
    lines += [
        f"Base scenario `{Path(spec.scenario).name}`, mode {spec.mode}; {_counts(rows)}.",
        "",
        "Factors: "
        + (
            ", ".join(f"`{f.key}` ({f.distribution} {toml_format.toml_value(list(f.args))})" for f in spec.factors)
            or "none"
        )
        + (f"; {spec.samples} random samples, seed {spec.seed}" if spec.samples else "")
        + ".",
        "",
        "Percentiles over the completed runs (error norms over x y z, roll pitch yaw, q1 q2; metric "
        "window after the scenario's transient):",
        "",
    ]
    lines += percentile_table(completed)
    for key in grid:
        levels = _levels(rows, key)
        if len(levels) > MAX_LEVELS:
            continue
        for level in levels:
            sub = [r for r in rows if _same(r.get(key), level)]
            lines += ["", f"`{key}` = {_label(level)}: {_counts(sub)}", ""]
            lines += percentile_table([r for r in sub if r.get("status") == "completed"])
    failed = [r for r in rows if r.get("status") != "completed"]
    if failed:
        lines += [
            "",
            f"Runs not completed ({len(failed)}; the first 10):",
            "",
            "| run | status | reason | factors |",
            "|---|---|---|---|",
        ]
        for r in failed[:10]:
            lines.append(
                f"| {r['run_id']} | {r.get('status')} | {r.get('reason') or ''} | "
                + ", ".join(f"{k} = {_label(r.get(k))}" for k in factors)
                + " |"
            )
    paths = [out_dir / "summary.md"]
    pngs = _figures(out_dir, completed, spec, grid, factors, rows) if figures else []
    if figures and failed:
        pngs += _failures(out_dir, rows, spec, factors)
    if pngs:
        lines += ["", "Figures: " + ", ".join(f"[{p.name}]({p.name})" for p in pngs)]
    paths[0].write_text("\n".join(lines) + "\n")
    return paths + pngs


def _log_scale(v: np.ndarray) -> bool:
    """Errors spread over more than two decades read on a log scale."""
    return bool(v.size and v.min() > 0 and v.max() > 100 * v.min())


def _group_key(rows, grid) -> str | None:
    """A grid factor with few levels to colour by (the first one)."""
    for key in grid:
        if 1 < len(_levels(rows, key)) <= MAX_LEVELS:
            return key
    return None


def _figures(
    out_dir: Path, rows: list[dict], spec, grid: list[str], factors: list[str], every_run: list[dict]
) -> list[Path]:
    """The figures of the completed runs (rows); the heat map's cells are every run's
    (every_run), so that a cell where runs failed is marked, not dropped."""
    if not rows:
        return []
    paths = []
    group = _group_key(rows, grid)
    groups = (
        [(f"{group} = {_label(v)}", [r for r in rows if _same(r.get(group), v)]) for v in _levels(rows, group)]
        if group
        else [("all runs", rows)]
    )
    metrics = [(c, l) for c, l in METRICS if np.isfinite(_values(rows, c)).any()]
    # distributions: histogram and empirical CDF per metric
    fig = new_figure(figsize=(10, 2.6 * len(metrics)), layout="constrained")
    axes = fig.subplots(len(metrics), 2, squeeze=False)
    for (col, label), (ax_h, ax_c) in zip(metrics, axes):
        every = _values(rows, col)
        every = every[np.isfinite(every)]
        log = _log_scale(every)
        bins = np.geomspace(every.min(), every.max(), 41) if log else 40
        for name, sub in groups:
            v = _values(sub, col)
            v = np.sort(v[np.isfinite(v)])
            if not v.size:
                continue
            ax_h.hist(v, bins=bins, alpha=0.6, label=name)
            ax_c.step(v, np.arange(1, v.size + 1) / v.size, where="post", label=name)
        if log:
            ax_h.set_xscale("log")
            ax_c.set_xscale("log")
        ax_h.set_xlabel(label)
        ax_h.set_ylabel("runs")
        ax_c.set_xlabel(label)
        ax_c.set_ylabel("fraction of runs <=")
        ax_c.grid(True, alpha=0.3)
    axes[0][1].legend(fontsize=8)
    fig.suptitle(f"campaign {spec.name}: distributions of the error metrics")
    paths.append(save(fig, out_dir / "distributions.png"))
    # each metric against each factor
    shown = [k for k in factors if k != group or len(factors) == 1]
    if shown:
        fig = new_figure(figsize=(3.4 * len(shown), 2.6 * len(metrics)), layout="constrained")
        axes = fig.subplots(len(metrics), len(shown), squeeze=False)
        for i, (col, label) in enumerate(metrics):
            log = _log_scale(_values(rows, col)[np.isfinite(_values(rows, col))])
            for j, key in enumerate(shown):
                ax = axes[i][j]
                if log:
                    ax.set_yscale("log")
                for name, sub in groups:
                    x = [r.get(key) for r in sub]
                    numeric = all(is_number(v) for v in x)
                    levels = _levels(rows, key)
                    xs = np.array(x, dtype=float) if numeric else np.array([levels.index(v) for v in x], float)
                    ax.plot(xs, _values(sub, col), ".", ms=3, alpha=0.6, label=name)
                    if not numeric:
                        ax.set_xticks(range(len(levels)), [_label(v)[:12] for v in levels], fontsize=7)
                if i == len(metrics) - 1:
                    ax.set_xlabel(key, fontsize=8)
                if j == 0:
                    ax.set_ylabel(label, fontsize=8)
        if group:
            axes[0][-1].legend(fontsize=7)
        fig.suptitle(f"campaign {spec.name}: each error metric against each factor")
        paths.append(save(fig, out_dir / "metrics_vs_factors.png"))
    # a two-factor grid: the median of each metric per cell
    if len(grid) == 2:
        kx, ky = grid
        lx, ly = (_ordered(_levels(every_run, k)) for k in grid)
        fig = new_figure(figsize=(max(6.0, 4.2 * len(metrics)), 3.6), layout="constrained")
        axes = fig.subplots(1, len(metrics), squeeze=False)[0]
        cells = {
            (a, b): [r for r in every_run if _same(r.get(kx), vx) and _same(r.get(ky), vy)]
            for a, vx in enumerate(lx)
            for b, vy in enumerate(ly)
        }
        for ax, (col, label) in zip(axes, metrics):
            z = np.full((len(ly), len(lx)), np.nan)
            for (a, b), cell in cells.items():
                v = _values([r for r in cell if r.get("status") == "completed"], col)
                v = v[np.isfinite(v)]
                z[b, a] = np.median(v) if v.size else math.nan
            from matplotlib import colormaps

            cmap = colormaps["viridis"].with_extremes(bad="0.85")  # no completed run: grey, marked below
            im = ax.imshow(np.ma.masked_invalid(z), origin="lower", aspect="auto", cmap=cmap)
            for (a, b), cell in cells.items():
                failed = sum(r.get("status") != "completed" for r in cell)
                if failed:  # the runs that diverged or failed, in their cell
                    ax.text(
                        a,
                        b,
                        f"{failed}/{len(cell)}\nfailed",
                        ha="center",
                        va="center",
                        fontsize=6,
                        color="crimson",
                        fontweight="bold",
                    )
            ax.set_xticks(range(len(lx)), [_label(v)[:12] for v in lx], fontsize=7)
            ax.set_yticks(range(len(ly)), [_label(v)[:12] for v in ly], fontsize=7)
            ax.set_xlabel(kx, fontsize=8)
            ax.set_ylabel(ky, fontsize=8)
            ax.set_title(f"median {label}", fontsize=8)
            fig.colorbar(im, ax=ax)
        fig.suptitle(f"campaign {spec.name}: median error over the two-factor grid")
        paths.append(save(fig, out_dir / "heatmap.png"))
    return paths


def _failures(out_dir: Path, rows: list[dict], spec, factors: list[str]) -> list[Path]:
    """failures.png: the fraction of runs that did not complete, per bin of each numeric factor."""
    numeric = [k for k in factors if all(is_number(r.get(k)) for r in rows) and len(_levels(rows, k)) > 1]
    if not numeric:
        return []
    fig = new_figure(figsize=(3.6 * len(numeric), 3.0), layout="constrained")
    axes = fig.subplots(1, len(numeric), squeeze=False)[0]
    bad = np.array([r.get("status") != "completed" for r in rows])
    for ax, key in zip(axes, numeric):
        x = _values(rows, key)
        edges = np.linspace(np.nanmin(x), np.nanmax(x), min(11, len(_levels(rows, key)) + 1))
        idx = np.clip(np.digitize(x, edges) - 1, 0, len(edges) - 2)
        frac = [bad[idx == b].mean() if np.any(idx == b) else 0.0 for b in range(len(edges) - 1)]
        ax.bar(edges[:-1], frac, width=np.diff(edges), align="edge", edgecolor="k", alpha=0.7)
        ax.set_xlabel(key, fontsize=8)
        ax.set_ylim(0, 1)
    axes[0].set_ylabel("fraction not completed")
    fig.suptitle(f"campaign {spec.name}: where runs diverged or failed")
    return [save(fig, out_dir / "failures.png")]
