"""Markdown tables in the paper's layout (ours next to the paper's numbers) and tidy CSV.

A *group* is ``{"method": str, "params": dict, "agg": aggregate(...)}``, optionally with
``"settings"`` (the resolved settings it stands for), ``"records"`` (its scored episode
records), ``"versions"`` (list of version dicts) and ``"git_revs"`` (list of str) for the footer;
``group_records`` builds groups from ``ResultStore.records()`` rows.
"""

from __future__ import annotations

import csv
import datetime as _dt
from collections import Counter
from pathlib import Path
from typing import Any

from coord.analysis.labels import KEY_PARAMS, row_label, same_value
from coord.analysis.metrics import aggregate
from coord.analysis.paper_tables import RATES, STATS, is_number
from coord.errors import CoordError
from coord.experiments.provenance import cpu_name
from coord.experiments.store.rows import canonical_params, git_revision, package_versions
from coord.sim.record import OUTCOMES, every_solve_failed

_ROBOT_COLS = ("rcr", "scr", "coll", "dead", *STATS)
COLUMNS = {"table1": ("scr", "coll", "dead", *STATS), "table2": _ROBOT_COLS, "table3": _ROBOT_COLS}
HEADERS = {"scr": "SCR [%]", "rcr": "RCR [%]", "coll": "Coll. [%]", "dead": "Dead. [%]",
           "t_conv": "T_conv [s]", "dist_ratio": "Dist. ratio [%]", "tpi": "TPI [s]",
           "radius_m": "Radius [m]", "density_pct": "Density [%]", "attractors": "Attractors",
           "setup": "Use case"}
_ROMAN = ("I", "II", "III", "IV", "V", "VI", "VII", "VIII", "IX", "X")
CAPTION = ("Cells: ours (paper). Rates in % with 95 % Wilson interval; mean ± sample std;"
           " T_conv and Dist. ratio over converged runs; TPI = mean controller time per"
           " iteration (paper: Python 3.8, Intel i7-13700); n notes episodes with no result"
           " (failed), whose every solver call failed (unsolved), and runs stored with"
           " several seeds.")


def _flat(settings: dict[str, Any]) -> dict[str, Any]:
    """Resolved settings as label keys: scenario keys plain, controller keys ``method.key``."""
    method = settings.get("method", "")
    out = {k: v for k, v in settings.get("scenario", {}).items() if k != "family"}
    out.update({f"{method}.{k}": v for k, v in settings.get("config", {}).items()})
    return out


def committed(rev: str | None) -> bool:
    """Whether a row's git revision names a committed tree (not ``+dirty``, not unknown)."""
    return bool(rev) and not rev.endswith("+dirty")


def group_records(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Group store rows by (method, resolved settings), one row per episode key, and
    aggregate their ``record`` dicts (episodes that failed or timed out are counted apart:
    ``agg["n_failed"]``, ``agg["n_timeout"]``). Rows without settings (plain dicts) group by
    params. Groups whose params coincide but whose settings differ get the differing
    settings in their ``params`` (so their labels differ)."""
    buckets: dict[tuple[str, str], dict[str, dict[str, Any]]] = {}
    for i, row in enumerate(rows):
        settings = row.get("settings")
        ident = canonical_params(settings) if settings else canonical_params(row["params"])
        buckets.setdefault((row["method"], ident), {}).setdefault(row.get("key") or str(i), row)
    groups = []
    for (method, _), by_key in buckets.items():
        items = list(by_key.values())
        versions: list[dict[str, Any]] = []
        for it in items:
            if it.get("versions") and it["versions"] not in versions:
                versions.append(it["versions"])
        revs = sorted({it["git_rev"] for it in items if it.get("git_rev")})
        scored = [it["record"] for it in items if it["record"].get("outcome") in OUTCOMES]
        agg = aggregate(scored)
        for outcome in ("failed", "timeout"):
            agg[f"n_{outcome}"] = sum(1 for it in items if it["record"].get("outcome") == outcome)
        agg["n_unsolved"] = sum(every_solve_failed(r) for r in scored)
        per_run = Counter((it.get("experiment"), it.get("run")) for it in items)
        agg["n_pooled"] = sum(n for n in per_run.values() if n > 1)  # runs stored twice
        groups.append({"method": method, "params": dict(items[0]["params"]),
                       "settings": items[0].get("settings"), "agg": agg, "records": scored,
                       "versions": versions, "git_revs": revs,
                       "n_dirty": sum(1 for it in items if not committed(it.get("git_rev")))})
    groups.sort(key=lambda g: (g["method"], canonical_params(g["params"]),
                               canonical_params(g["settings"] or {})))
    _disambiguate(groups)
    return groups


def _disambiguate(groups: list[dict[str, Any]]) -> None:
    clash: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for g in groups:
        clash.setdefault((g["method"], canonical_params(g["params"])), []).append(g)
    for same in clash.values():
        if len(same) < 2 or not all(g["settings"] for g in same):
            continue
        flats = [_flat(g["settings"]) for g in same]
        keys = sorted({k for f in flats for k in f})
        differ = [k for k in keys if len({canonical_params({"v": f.get(k)}) for f in flats}) > 1]
        for g, f in zip(same, flats):
            g["params"].update({k: f.get(k) for k in differ})


def _setup(params: dict[str, Any]) -> str:
    """Table V's use case of a run's parameters: clearing the way (a clear_way grid names
    `attractors`), room reconfiguration with or without disturbances."""
    if "attractors" in params:
        return "clearing_the_way"
    if params.get("disturbances") == "random":
        return "room_reconfiguration_disturbed"
    return "room_reconfiguration"


def key_value(params: dict[str, Any], key: str | None) -> Any:
    """The value of a paper table's key (its rows' first column) in a group's params."""
    if key is None:
        return None
    if key == "setup" and "setup" not in params:
        return _setup(params)
    return params.get(KEY_PARAMS.get(key, key), params.get(key))


def _sortable(v: Any) -> tuple[int, float, str]:
    return (0, float(v), "") if is_number(v) else (1, 0.0, str(v))


def _fmt_tpi(v: float) -> str:
    return f"{v:.3f}" if v >= 0.01 else f"{v:.2g}" if v >= 1e-4 else f"{v:.1e}"


def _ours(name: str, agg: dict[str, Any] | None) -> str:
    v = agg.get(name) if agg else None
    if v is None:
        return "-"
    if name in ("scr", "coll", "dead"):
        lo, hi = agg[f"{name}_ci"]
        return f"{100 * v:.0f} [{100 * lo:.0f}-{100 * hi:.0f}]"
    if name == "rcr":
        return f"{100 * v:.1f}"
    if name == "tpi":
        return _fmt_tpi(v[0])
    if name == "dist_ratio":
        return f"{100 * v[0]:.0f} ± {100 * v[1]:.0f}"
    return f"{v[0]:.1f} ± {v[1]:.1f}"


def _paper(name: str, prow: dict[str, Any] | None) -> str:
    v = prow.get(name) if prow else None
    if v is None:
        return "-"
    if name in RATES:
        return f"{v:g}"
    if name == "tpi":
        return f"{v[0]:.3f}"
    digits = 1 if name == "t_conv" else 0
    return f"{v[0]:.{digits}f} ± {v[1]:.{digits}f}"


def _columns(table_id: str, rows: list[dict[str, Any]]) -> tuple[str, ...]:
    if table_id in COLUMNS:
        return COLUMNS[table_id]
    present = [c for c in RATES + STATS if any(c in r for r in rows)]
    return tuple(present) if present else RATES + STATS


def _entries(groups: list[dict[str, Any]], rows: list[dict[str, Any]], key: str | None
             ) -> list[tuple[Any, str, dict[str, Any] | None, dict[str, Any] | None]]:
    """One entry ``(key value, method, paper row, group)`` per table row, in paper order."""
    used: set[int] = set()
    out = []
    ours = {g["method"] for g in groups}
    for prow in [r for r in rows if r["method"] in ours]:  # only the methods we ran
        kv = prow.get(key) if key else None
        hits = [i for i, g in enumerate(groups) if g["method"] == prow["method"]
                and same_value(key_value(g["params"], key), kv)]
        used.update(hits)
        found = [groups[i] for i in hits] or [None]
        out += [(kv, prow["method"], prow, g) for g in found]
    keyvals = [e[0] for e in out]
    methods = list(dict.fromkeys(r["method"] for r in rows))

    def rank(item: tuple[int, Any]) -> tuple[Any, ...]:
        i, (kv, method, _, _) = item
        k_rank = next((j for j, x in enumerate(keyvals) if same_value(x, kv)), None)
        k = (0, k_rank) if k_rank is not None else (1, _sortable(kv))
        m = (0, methods.index(method)) if method in methods else (1, method)
        return (k, m, i)

    extra = [(key_value(g["params"], key), g["method"], None, g)
             for i, g in enumerate(groups) if i not in used]
    return [e for _, e in sorted(enumerate(out + extra), key=rank)]


def _footer(groups: list[dict[str, Any]], date: str | None) -> str:
    versions = [v for g in groups for v in g.get("versions") or []]
    revs = sorted({r for g in groups for r in g.get("git_revs") or []})
    if not versions:
        versions = [package_versions()]
    if not revs:
        revs = [r for r in (git_revision(),) if r]
    distinct = [v for i, v in enumerate(versions) if v not in versions[:i]]
    vtext = "; ".join(", ".join(f"{k} {v}" for k, v in sorted(d.items()) if v) for d in distinct)
    return (f"Generated {date or _dt.date.today().isoformat()} | git {', '.join(revs) or '-'}"
            f" | CPU {cpu_name()} | {vtext}")


def markdown_table(table_id: str, groups: list[dict[str, Any]], paper: dict[str, Any], *,
                   date: str | None = None) -> str:
    """A Markdown table ``table_id`` with cells "ours (paper)".

    ``paper`` is the dict of ``load_paper_tables`` (or one of its tables). Paper rows without
    our results are listed with '-' for ours; our rows without a paper row get "(-)".
    """
    table = paper if "row" in paper or "title" in paper else paper.get(table_id, {})
    rows = table.get("row", [])
    key = table.get("key")
    cols = _columns(table_id, rows)
    show_density = key not in (None, "density_pct") and any("density_pct" in r for r in rows)
    heads = ([HEADERS.get(key, key.replace("_", " ").capitalize())] if key else [])
    heads += (["Density [%]"] if show_density else []) + ["Method", "n"]
    entries = _entries(groups, rows, key)
    timeouts = any(e[3] and e[3]["agg"].get("n_timeout") for e in entries)
    heads += (["Timeout"] if timeouts else []) + [HEADERS[c] for c in cols]
    cells = [(e[0], e[1]) for e in entries]
    lines = []
    for kv, method, prow, group in entries:
        dup = sum(1 for c in cells if c[0] == kv and c[1] == method) > 1
        line = [f"{kv:g}" if is_number(kv) else str(kv)] if key else []
        if show_density:  # from the paper row of the same key value
            dens = [r["density_pct"] for r in rows if "density_pct" in r and same_value(r[key], kv)]
            line.append(f"{dens[0]:g}" if dens else "-")
        agg = group["agg"] if group else None
        line += [row_label(group, method, key, dup), _n_cell(agg)]
        if timeouts:
            line.append(str(agg.get("n_timeout", 0)) if agg else "0")
        line += [f"{_ours(c, agg)} ({_paper(c, prow)})" for c in cols]
        lines.append("| " + " | ".join(line) + " |")
    num = table_id[5:] if table_id.startswith("table") else ""
    name = f"Table {_ROMAN[int(num) - 1]}" if num.isdigit() and 0 < int(num) <= 10 else table_id
    head = [f"### {name}: {table.get('title', table_id)}", "", CAPTION, "",
            "| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    return "\n".join(head + lines + ["", _footer(groups, date), ""])


def _n_cell(agg: dict[str, Any] | None) -> str:
    """Scored episodes, then those that failed (no result), those whose every solver call
    failed, and those of runs stored with more than one seed: "97, 3 failed, 2 unsolved"."""
    if not agg:
        return "0"
    notes = [f"{agg[k]} {what}" for k, what in (
        ("n_failed", "failed"), ("n_unsolved", "unsolved"),
        ("n_pooled", "pooled from several seeds per run")) if agg.get(k)]
    return ", ".join([str(agg["n"]), *notes])


def csv_row(group: dict[str, Any]) -> dict[str, Any]:
    """The flat CSV fields of one group (None -> empty cell)."""
    agg, out = group["agg"], {"method": group["method"]}
    out["params"] = canonical_params(group["params"])
    out.update({f"param_{k}": v for k, v in sorted(group["params"].items())})
    out["n"], out["n_converged"] = agg.get("n"), agg.get("n_converged")
    out["n_failed"], out["n_timeout"] = agg.get("n_failed", 0), agg.get("n_timeout", 0)
    out["n_unsolved"], out["n_pooled"] = agg.get("n_unsolved", 0), agg.get("n_pooled", 0)
    for name in ("scr", "coll", "dead"):
        ci = agg.get(f"{name}_ci") or (None, None)
        out.update({name: agg.get(name), f"{name}_lo": ci[0], f"{name}_hi": ci[1]})
    out["rcr"], out["min_clearance"] = agg.get("rcr"), agg.get("min_clearance")
    for name in ("t_conv", "dist_ratio", "tpi", "makespan"):
        ms = agg.get(name) or (None, None)
        out.update({f"{name}_{f}": x for f, x in zip(("mean", "std"), ms)})
    return out


def write_csv(groups: list[dict[str, Any]], path: str | Path) -> None:
    """Write one tidy CSV row per group (parent directories are created)."""
    rows = [csv_row(g) for g in groups]
    keys = list(dict.fromkeys(k for r in rows for k in r))
    param_cols = sorted(k for k in keys if k.startswith("param_"))
    fields = ["method", "params", *param_cols]
    fields += [k for k in keys if k not in fields]
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "w", newline="", encoding="utf-8") as fh:
            writer = csv.DictWriter(fh, fieldnames=fields, restval="")
            writer.writeheader()
            writer.writerows({k: ("" if v is None else v) for k, v in r.items()} for r in rows)
    except OSError as exc:
        raise CoordError(f"cannot write CSV: {exc.strerror or exc}", file=str(path)) from exc
