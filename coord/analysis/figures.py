"""Figures of the reproduction report, per paper table, drawn from grouped store rows
(`tables.group_records`, which carry each group's episode ``records``) and the paper's rows.

- ``outcomes``: stacked bars of converged / deadlock / collision per configuration and key
  value, each segment with its 95 % Wilson interval, the paper's values as markers beside ours;
- ``spread``: box plots (outliers shown, n stated) of convergence time and distance ratio over
  converged runs, and the distance ratio on the runs that all compared configurations
  converged on (same episode seeds), the paper's mean +- std beside them;
- ``tpi``: controller time per iteration on a log axis beside the paper's.

Each is drawn twice where a table holds variants: the paper's configuration of every method,
then the variants beside it (`figure_sets`).
"""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Any

import numpy as np

from coord import config
from coord.analysis.labels import config_tag, key_param, same_value, short_label
from coord.analysis.metrics import wilson_interval
from coord.analysis.tables import key_value
from coord.errors import CoordError

OUTCOME_COLORS = {"converged": "#4c9a2a", "deadlock": "#f0a030", "collision": "#c8372d"}
PAIRED_MIN_SCR = 0.5  # configurations converging in fewer than half of their runs stay out of
# the paired comparison, and so do those with fewer runs than the panel's largest count


def by_key(groups: list[dict[str, Any]], key: str | None,
           order: list[str] | None = None) -> list[tuple[Any, list[dict]]]:
    """Groups split by their key value (one ``(None, groups)`` for a table without a key),
    each list in the methods' ``order`` (the paper's), the paper's equations first."""
    order = order or []

    def rank(g: dict[str, Any]) -> tuple[Any, ...]:
        m = g["method"]
        tag = config_tag(g["params"], key)
        return (order.index(m) if m in order else len(order), m, tag != "paper eqs", tag)

    if key is None:
        return [(None, sorted(groups, key=rank))]
    values = sorted({key_value(g["params"], key) for g in groups},
                    key=lambda v: (v is None, str(v) if isinstance(v, str) else "", v or 0))
    return [(v, sorted([g for g in groups if key_value(g["params"], key) == v], key=rank))
            for v in values]


def paper_row(paper_rows: list[dict[str, Any]], method: str, key: str | None,
              value: Any) -> dict[str, Any] | None:
    for row in paper_rows:
        if row["method"] == method and (key is None or (
                value is not None and same_value(row[key], value))):
            return row
    return None


def outcome_shares(records: list[dict[str, Any]]) -> dict[str, tuple[float, float, float]]:
    """Per outcome: (rate, Wilson lo, Wilson hi)."""
    n = len(records)
    out = {}
    for name in OUTCOME_COLORS:
        k = sum(1 for r in records if r["outcome"] == name)
        out[name] = (k / n, *wilson_interval(k, n)) if n else (0.0, 0.0, 0.0)
    return out


def paper_shares(row: dict[str, Any] | None) -> dict[str, float] | None:
    """The paper's outcome rates as fractions (converged = scr, or 100 - coll - dead)."""
    if row is None or "coll" not in row or "dead" not in row:
        return None
    conv = row.get("scr", max(0.0, 100.0 - row["coll"] - row["dead"]))
    return {"converged": conv / 100, "deadlock": row["dead"] / 100,
            "collision": row["coll"] / 100}


def converged_values(records: list[dict[str, Any]], field: str,
                     seeds: set[int] | None = None) -> list[float]:
    return [float(r[field]) for r in records if r["outcome"] == "converged"
            and r.get(field) is not None and (seeds is None or r.get("seed") in seeds)]


def paired_seeds(groups: list[dict[str, Any]]) -> tuple[set[int], list[dict[str, Any]]]:
    """Seeds every compared configuration converged on, and the compared configurations
    (as many runs as the most-run configuration, SCR at least PAIRED_MIN_SCR)."""
    most = max((len(g["records"]) for g in groups), default=0)
    chosen = [g for g in groups if len(g["records"]) == most
              and sum(r["outcome"] == "converged" for r in g["records"])
              >= PAIRED_MIN_SCR * len(g["records"])]
    sets = [{r.get("seed") for r in g["records"] if r["outcome"] == "converged"} for g in chosen]
    return (set.intersection(*sets) if sets else set()), chosen


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110)
    except (OSError, ValueError) as exc:
        raise CoordError(f"cannot write the figure ({exc})", file=str(path)) from None
    finally:
        _plt().close(fig)


def _panel_title(key: str | None, value: Any, paper_rows: list[dict[str, Any]]) -> str:
    if key is None:
        return ""
    dens = [r.get("density_pct") for r in paper_rows if value is not None
            and same_value(r[key], value) and "density_pct" in r]
    shown = f"{value:g}" if isinstance(value, (int, float)) else str(value).replace("_", " ")
    return f"{key_param(key)} = {shown}" + (f" (density {dens[0]:g} %)" if dens else "")


def _short(text: str, width: int = 75) -> str:
    """A figure label cut to `width` characters (the tables carry the full one)."""
    return text if len(text) <= width else text[: width - 3] + "..."


def outcomes_figure(groups: list[dict[str, Any]], table: dict[str, Any], path: Path) -> None:
    """Stacked horizontal outcome bars with Wilson intervals, one row per configuration (so
    many variant rows stay readable), one panel per key value; paper markers above each bar."""
    plt = _plt()
    key, rows = table.get("key"), table.get("row", [])
    panels = by_key(groups, key, list(dict.fromkeys(r["method"] for r in rows)))
    sizes = [max(len(gs), 1) for _, gs in panels]
    fig, axes = plt.subplots(len(panels), 1, squeeze=False,
                             figsize=(8.5, 1.6 + 0.32 * sum(sizes) + 0.5 * len(panels)),
                             gridspec_kw={"height_ratios": sizes})
    shown: set[str] = set()
    for ax, (value, gs) in zip(axes[:, 0], panels):
        for i, g in enumerate(gs):
            y, left = len(gs) - 1 - i, 0.0  # the first configuration on top
            for name, (rate, lo, hi) in outcome_shares(g["records"]).items():
                ax.barh(y, rate, 0.6, left=left, color=OUTCOME_COLORS[name],
                        label=None if name in shown else name)
                shown.add(name)
                if rate > 0 or hi > 0:
                    ax.errorbar(left + rate, y - 0.12, xerr=[[rate - lo], [hi - rate]],
                                fmt="none", ecolor="k", elinewidth=0.8, capsize=2)
                left += rate
            ps = paper_shares(paper_row(rows, g["method"], key, value))
            if ps is not None:
                top = 0.0
                for name, marker, text in (("converged", "D", "paper: converged"),
                                           ("deadlock", "v", "paper: converged + deadlock")):
                    top += ps[name]
                    ax.plot(min(top, 1.0), y + 0.38, marker, color=OUTCOME_COLORS[name],
                            mec="k", ms=6, label=None if text in shown else text)
                    shown.add(text)
        ax.set_yticks(range(len(gs)), [f"{_short(short_label(g, key))} (n={len(g['records'])})"
                                       for g in reversed(gs)], fontsize=7)
        ax.set_xlim(0, 1.05)
        ax.set_ylim(-0.6, len(gs) - 0.4)
        ax.set_title(_panel_title(key, value, rows), fontsize=9, loc="left")
    axes[-1][0].set_xlabel("share of runs")
    handles, labels = [], []
    for ax in axes[:, 0]:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="lower center", ncol=5, fontsize=7, frameon=False)
    fig.suptitle(textwrap.fill(f"{table.get('title', '')}: outcomes (bars: ours, 95 % Wilson "
                               "intervals; markers: the paper)", 100), fontsize=9)
    fig.tight_layout(rect=(0, 0.05, 1, 0.97))
    _save(fig, path)


def _boxes(ax, data: list[list[float]], labels: list[str], paper: list[list[float] | None],
           ylabel: str) -> None:
    ax.set_ylabel(ylabel, fontsize=8)
    if not data:
        ax.text(0.5, 0.5, "no configuration to compare", ha="center", transform=ax.transAxes)
        return
    pos = np.arange(len(data))
    shown = [d if d else [np.nan] for d in data]
    ax.boxplot(shown, positions=pos, widths=0.5, showfliers=True,
               flierprops={"markersize": 2.5, "alpha": 0.6})
    for i, p in enumerate(paper):
        if p is not None:
            ax.errorbar(i + 0.35, p[0], yerr=p[1], fmt="D", color="#1f5fa8", ms=4, capsize=2,
                        label="paper mean ± std" if i == min(j for j, q in enumerate(paper)
                                                             if q is not None) else None)
    ax.set_xticks(pos, [f"{lab}\nn={len(d)}" for lab, d in zip(labels, data)], rotation=60,
                  ha="right", fontsize=7)


def spread_figure(groups: list[dict[str, Any]], table: dict[str, Any], path: Path) -> None:
    """Rows: key values; columns: T_conv, distance ratio (converged runs), distance ratio on
    the seeds all compared configurations converged on."""
    plt = _plt()
    key, rows = table.get("key"), table.get("row", [])
    panels = by_key(groups, key, list(dict.fromkeys(r["method"] for r in rows)))
    width = max(len(g) for _, g in panels)
    fig, axes = plt.subplots(len(panels), 3, squeeze=False,
                             figsize=(3 * (1.2 + 0.42 * width), 4.4 * len(panels)))
    for row_axes, (value, gs) in zip(axes, panels):
        labels = [short_label(g, key) for g in gs]
        prows = [paper_row(rows, g["method"], key, value) for g in gs]
        t = [converged_values(g["records"], "t_conv_s") for g in gs]
        _boxes(row_axes[0], t, labels, [p.get("t_conv") if p else None for p in prows],
               "convergence time [s]")
        d = [[100 * x for x in converged_values(g["records"], "dist_ratio")] for g in gs]
        pd = [p.get("dist_ratio") if p else None for p in prows]
        _boxes(row_axes[1], d, labels, pd, "distance ratio [%]")
        seeds, chosen = paired_seeds(gs)
        dc = [[100 * x for x in converged_values(g["records"], "dist_ratio", seeds)]
              for g in chosen]
        _boxes(row_axes[2], dc, [short_label(g, key) for g in chosen],
               [pd[gs.index(g)] for g in chosen], "distance ratio [%]")
        title = _panel_title(key, value, rows)
        row_axes[0].set_title(f"{title}\nconverged runs", fontsize=8)
        row_axes[1].set_title(f"{title}\nconverged runs", fontsize=8)
        row_axes[2].set_title(f"{title}\nthe {len(seeds)} seeds all of these converged on"
                              f"\n(the most-run configurations with SCR >= {PAIRED_MIN_SCR:.0%})",
                              fontsize=8)
        if any(p is not None for p in pd):
            row_axes[1].legend(fontsize=7)
    fig.tight_layout()
    _save(fig, path)


def tpi_figure(groups: list[dict[str, Any]], table: dict[str, Any], path: Path) -> None:
    """Mean controller time per iteration (all robots) per configuration, log axis; the
    paper's beside it."""
    plt = _plt()
    key, rows = table.get("key"), table.get("row", [])
    panels = by_key(groups, key, list(dict.fromkeys(r["method"] for r in rows)))
    fig, axes = plt.subplots(1, len(panels), squeeze=False, sharey=True,
                             figsize=(2.0 + 0.5 * max(len(g) for _, g in panels) * len(panels), 4.8))
    for ax, (value, gs) in zip(axes[0], panels):
        marked = False
        for i, g in enumerate(gs):
            tpi = [float(r["tpi_s"]) for r in g["records"] if r.get("tpi_s")]
            if tpi:
                ax.bar(i - 0.18, np.mean(tpi), 0.36, color="#4c72b0",
                       label="ours (2-core VM, sweep)" if i == 0 else None)
            p = paper_row(rows, g["method"], key, value)
            if p and p.get("tpi"):
                ax.bar(i + 0.18, p["tpi"][0], 0.36, color="#bbbbbb", hatch="//",
                       label=None if marked else "paper (i7-13700)")
                marked = True
        ax.set_yscale("log")
        ax.set_xticks(range(len(gs)), [short_label(g, key) for g in gs], rotation=60, ha="right",
                      fontsize=7)
        ax.set_title(_panel_title(key, value, rows), fontsize=9)
        ax.grid(axis="y", which="major", alpha=0.3)
    axes[0][0].set_ylabel("time per iteration [s]")
    axes[0][0].legend(fontsize=7)
    fig.suptitle(f"{table.get('title', '')}: controller time per iteration", fontsize=9)
    fig.tight_layout()
    _save(fig, path)


FIGURES = {"outcomes": outcomes_figure, "spread": spread_figure, "tpi": tpi_figure}
VARIANTS = "_variants"  # the file suffix of the figures of the variant configurations


def figure_sets(groups: list[dict[str, Any]], key: str | None) -> dict[str, list[dict]]:
    """The groups of each figure file, by file suffix: ``""`` the paper's configuration of
    every method (all configurations of a method run only in variants), ``VARIANTS`` every
    configuration of the methods also run in variants (the figures draw their paper
    configuration first), so the main figures stay readable however many variants a table
    holds."""
    paper = {g["method"] for g in groups if config_tag(g["params"], key) == "paper eqs"}
    varied = {g["method"] for g in groups if g["method"] in paper
              and config_tag(g["params"], key) != "paper eqs"}
    main = [g for g in groups if g["method"] not in paper
            or config_tag(g["params"], key) == "paper eqs"]
    sets = {"": main, VARIANTS: [g for g in groups if g["method"] in varied]}
    return {suffix: gs for suffix, gs in sets.items() if gs}


def write_figures(table_id: str, groups: list[dict[str, Any]], table: dict[str, Any],
                  directory: str | Path) -> list[Path]:
    """Write ``DIR/<table_id>_<figure>.png`` for every figure, and
    ``DIR/<table_id>_<figure>_variants.png`` where a method ran in variants; returns the
    paths."""
    paths = []
    for suffix, gs in figure_sets(groups, table.get("key")).items():
        for name, draw in FIGURES.items():
            path = config.output_file(directory, f"{table_id}_{name}{suffix}", ".png",
                                      field="table")
            draw(gs, table, path)
            paths.append(path)
    return paths
