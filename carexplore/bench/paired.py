"""``python -m carexplore.bench paired BASE NEW``: two `bench worlds` results, run by run.

A change to the exploration moves single runs by many points either way (docs/exploration-log.md
measures a paired SD of 8-16 points on `ring30` and `maze20`), so two settings are compared on
the same worlds, methods and seeds, pair by pair, not by their means alone.

BASE and NEW are comma lists of sources. A source is a `bench worlds --out` folder (its
worlds.csv, or, when a bench was stopped before it wrote one, its runs/*/summary.json), a
folder of run folders, or a worlds.csv / worlds.json file. A run is keyed by (world, method,
seed); one key twice on one side is an error, and keys on one side only are counted, not paired.

Per world and method, and per method over all worlds, it prints (and writes `--out`/paired.md,
paired.json):
- explored: the two means, the runs at 95% or more, the paired difference NEW - BASE in points
  (mean, SD), how many pairs went up and down, and the two-sided Wilcoxon signed-rank p over
  the pairs that differ (`scipy.stats.wilcoxon`; "—" under two such pairs);
- d90: how many runs reached 90%, and the geometric mean of NEW / BASE over the pairs where
  both did (below 1: NEW drives less to 90%);
- the README's comparison target, per side: the world-seeds where a method drives farther to
  90% than `frontier`, or frontier gets there and it does not;
- collisions per side, and the scenario keys whose values differ between the two sides (read
  from each run's summary.json where it is at hand), so a pairing of runs that differ in more
  than the setting under test shows.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import statistics
from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from carexplore.bench.common import fail, fmt_cell, wrote_line

Key = tuple[str, str, int]  # (world, method, seed)
FRONTIER = "frontier"
_CONFIG_SECTIONS = ("robot", "sensor", "map", "planner", "mi")
_CONFIG_SCALARS = ("duration_s", "stop_entropy_fraction")


class SourceError(ValueError):
    """A source that cannot be read; the message is one line naming it and the fix."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "base", metavar="BASE",
        help="comma list of bench worlds output folders, run folders, worlds.csv or worlds.json",
    )
    parser.add_argument("new", metavar="NEW", help="the same, for the setting under test")
    parser.add_argument("--out", default="bench_out", help="output folder (default bench_out/)")


# -- reading ------------------------------------------------------------------------------------


def _number(v: Any) -> float | None:
    """A CSV or JSON cell as a float; empty, null or "—" as None."""
    if v is None or v == "" or v == "—":
        return None
    x = float(v)
    return x if math.isfinite(x) else None


def _row(world: str, method: str, seed: Any, explored: Any, d90: Any, collisions: Any,
         summary: dict[str, Any] | None, source: str) -> dict[str, Any]:
    e = _number(explored)
    if e is None:
        raise SourceError(f"{source}: {world} {method} seed {seed} has no explored fraction")
    c = _number(collisions)
    return {
        "world": world, "method": method, "seed": int(seed), "explored": e,
        "d90_m": _number(d90), "collisions": None if c is None else int(c),
        "summary": summary, "source": source,
    }


def _summaries_under(folder: Path) -> dict[Key, dict[str, Any]]:
    """summary.json of each run folder in `folder` or in `folder`/runs, by key."""
    out: dict[Key, dict[str, Any]] = {}
    for runs in (folder / "runs", folder):
        for p in sorted(runs.glob("*/summary.json")):
            try:
                s = json.loads(p.read_text())
                out.setdefault((s["scenario"], s["method"], int(s["seed"])), s)
            except (OSError, ValueError, KeyError, TypeError):
                continue  # the table's rows stand without it; only the settings check is lost
    return out


def _table_rows(path: Path, records: Iterable[dict[str, Any]],
                summaries: dict[Key, dict[str, Any]]) -> list[dict[str, Any]]:
    rows = []
    for i, r in enumerate(records):
        try:
            key = (r["world"], r["method"], int(r["seed"]))
            rows.append(_row(*key, r["explored"], r.get("d90_m"), r.get("collisions"),
                             summaries.get(key), str(path)))
        except SourceError:
            raise
        except (KeyError, TypeError, ValueError) as e:
            raise SourceError(f"{path}: row {i + 1} lacks world, method, seed or explored "
                              f"({e!r}); give a bench worlds worlds.csv or worlds.json") from None
    return rows


def read_source(text: str) -> list[dict[str, Any]]:
    """The runs of one source (see the module docstring)."""
    path = Path(text)
    if not path.exists():
        raise SourceError(f"{text}: no such file or folder; give a bench worlds --out folder, "
                          "or its worlds.csv")
    folder = path if path.is_dir() else path.parent
    summaries = _summaries_under(folder)
    if path.is_dir():
        for name in ("worlds.csv", "worlds.json"):
            if (path / name).is_file():
                path = path / name
                break
        else:
            if not summaries:
                raise SourceError(f"{text}: holds no worlds.csv, worlds.json or run folders "
                                  "with a summary.json")
            return [_row(*k, s.get("explored_fraction"), s.get("d90_m"), s.get("collisions"),
                         s, f"{text} (run summaries)") for k, s in sorted(summaries.items())]
    try:
        if path.suffix == ".json":
            records = json.loads(path.read_text())
            if not isinstance(records, list):
                raise SourceError(f"{path}: expected a list of rows, as bench worlds writes")
        else:
            with open(path, newline="") as fh:
                records = list(csv.DictReader(fh))
    except SourceError:
        raise
    except (OSError, ValueError, UnicodeDecodeError) as e:
        raise SourceError(f"{path}: cannot be read as a bench table ({e})") from None
    return _table_rows(path, records, summaries)


def read_side(label: str, sources: str) -> dict[Key, dict[str, Any]]:
    """Every run of one side, by key; a key twice is an error."""
    runs: dict[Key, dict[str, Any]] = {}
    texts = [t.strip() for t in sources.split(",") if t.strip()]
    if not texts:
        raise SourceError(f"{label}: give at least one source")
    for t in texts:
        for r in read_source(t):
            key = (r["world"], r["method"], r["seed"])
            if key in runs:
                raise SourceError(
                    f"{label}: {key[0]} {key[1]} seed {key[2]} is in both {runs[key]['source']} "
                    f"and {r['source']}; give each run once")
            runs[key] = r
    return runs


# -- statistics ---------------------------------------------------------------------------------


def wilcoxon_p(diffs: list[float]) -> float | None:
    """Two-sided Wilcoxon signed-rank p over the non-zero differences (None under two)."""
    nz = [d for d in diffs if d != 0.0]
    if len(nz) < 2:
        return None
    from scipy.stats import wilcoxon

    return float(wilcoxon(nz).pvalue)


def geometric_mean(ratios: list[float]) -> float | None:
    return math.exp(statistics.fmean(math.log(r) for r in ratios)) if ratios else None


def compare_group(pairs: list[tuple[dict[str, Any], dict[str, Any]]]) -> dict[str, Any]:
    """The statistics of one group of (base, new) pairs (explored in %, d90 in m)."""
    b = [100.0 * p[0]["explored"] for p in pairs]
    n = [100.0 * p[1]["explored"] for p in pairs]
    d = [y - x for x, y in zip(b, n, strict=True)]
    both = [(p[0]["d90_m"], p[1]["d90_m"]) for p in pairs
            if p[0]["d90_m"] is not None and p[1]["d90_m"] is not None]
    return {
        "pairs": len(pairs),
        "explored_base": statistics.fmean(b),
        "explored_new": statistics.fmean(n),
        "at95_base": sum(x >= 95.0 for x in b),
        "at95_new": sum(x >= 95.0 for x in n),
        "diff_mean": statistics.fmean(d),
        "diff_sd": statistics.stdev(d) if len(d) > 1 else None,
        "up": sum(x > 0 for x in d),
        "down": sum(x < 0 for x in d),
        "wilcoxon_p": wilcoxon_p(d),
        "d90_reached_base": sum(p[0]["d90_m"] is not None for p in pairs),
        "d90_reached_new": sum(p[1]["d90_m"] is not None for p in pairs),
        "d90_pairs": len(both),
        "d90_ratio_gm": geometric_mean([y / x for x, y in both if x > 0 and y > 0]),
    }


def farther_than_frontier(runs: dict[Key, dict[str, Any]],
                          keys: Iterable[tuple[str, int]], method: str) -> list[str]:
    """The world-seeds where `method` drives farther to 90% than frontier, or frontier gets
    there and it does not (the README's target; pairs where neither gets there are not counted)."""
    out = []
    for world, seed in keys:
        m, f = runs.get((world, method, seed)), runs.get((world, FRONTIER, seed))
        if m is None or f is None or f["d90_m"] is None:
            continue
        if m["d90_m"] is None or m["d90_m"] > f["d90_m"]:
            out.append(f"{world}/{seed}")
    return out


def _config(summary: dict[str, Any] | None) -> dict[str, Any] | None:
    try:
        sc = summary["provenance"]["scenario"]  # type: ignore[index]
    except (KeyError, TypeError):
        return None
    flat = {f"{sec}.{k}": v for sec in _CONFIG_SECTIONS for k, v in (sc.get(sec) or {}).items()}
    flat.update({k: sc.get(k) for k in _CONFIG_SCALARS})
    return flat


def setting_differences(pairs: list[tuple[dict[str, Any], dict[str, Any]]]) -> dict[str, Any]:
    """Scenario keys whose values differ within pairs ({key: {"values": [...], "pairs": n}})
    over the pairs whose summaries both sides hold, and the commits on each side."""
    diffs: dict[str, dict[str, Any]] = {}
    checked = 0
    commits: dict[str, set[str]] = {"base": set(), "new": set()}
    for b, n in pairs:
        for side, r in (("base", b), ("new", n)):
            c = ((r["summary"] or {}).get("provenance") or {}).get("git_commit")
            if c:
                commits[side].add(str(c)[:7])
        cb, cn = _config(b["summary"]), _config(n["summary"])
        if cb is None or cn is None:
            continue
        checked += 1
        for k in sorted(set(cb) | set(cn)):
            if cb.get(k) != cn.get(k):
                e = diffs.setdefault(k, {"values": set(), "pairs": 0})
                e["values"].add(f"{cb.get(k)!r} -> {cn.get(k)!r}")
                e["pairs"] += 1
    return {
        "pairs_checked": checked,
        "keys": {k: {"values": sorted(v["values"]), "pairs": v["pairs"]}
                 for k, v in diffs.items()},
        "commits": {s: sorted(c) for s, c in commits.items()},
    }


def compare(base: dict[Key, dict[str, Any]], new: dict[Key, dict[str, Any]]) -> dict[str, Any]:
    """Everything the report shows, as data (paired.json)."""
    keys = sorted(set(base) & set(new), key=lambda k: (k[1], k[0], k[2]))
    if not keys:
        raise SourceError("BASE and NEW share no (world, method, seed); run the same worlds, "
                          "methods and seeds on both sides")
    by_group: dict[tuple[str, str], list] = defaultdict(list)
    by_method: dict[str, list] = defaultdict(list)
    for k in keys:
        by_group[(k[1], k[0])].append((base[k], new[k]))
        by_method[k[1]].append((base[k], new[k]))
    paired = set(keys)
    targets = {}
    for m in sorted(by_method):
        if m == FRONTIER or FRONTIER not in by_method:
            continue
        # only world-seeds whose two methods are paired, so both sides count the same ones
        ws = sorted({(w, s) for (w, mm, s) in keys
                     if mm == m and (w, FRONTIER, s) in paired})
        targets[m] = {
            side: farther_than_frontier(runs, ws, m)
            for side, runs in (("base", base), ("new", new))
        }
    all_pairs = [(base[k], new[k]) for k in keys]
    return {
        "pairs": len(keys),
        "only_base": [list(k) for k in sorted(set(base) - set(new))],
        "only_new": [list(k) for k in sorted(set(new) - set(base))],
        "methods": {m: compare_group(p) for m, p in sorted(by_method.items())},
        "worlds": [
            {"method": m, "world": w, **compare_group(p)}
            for (m, w), p in sorted(by_group.items())
        ],
        "farther_than_frontier": targets,
        "collisions": {
            side: sum(r["collisions"] or 0 for r in (p[i] for p in all_pairs))
            for i, side in enumerate(("base", "new"))
        },
        "settings": setting_differences(all_pairs),
    }


# -- report -------------------------------------------------------------------------------------


def format_p(p: float | None) -> str:
    return "—" if p is None else ("< 0.001" if p < 0.001 else f"{p:.3f}")


def _cells(g: dict[str, Any]) -> str:
    sd = fmt_cell(g["diff_sd"], 1)
    return (
        f"{g['pairs']} | {g['explored_base']:.1f} / {g['explored_new']:.1f} | "
        f"{g['at95_base']} / {g['at95_new']} | {g['diff_mean']:+.1f} ({sd}) | "
        f"{g['up']} / {g['down']} | {format_p(g['wilcoxon_p'])} | "
        f"{g['d90_reached_base']} / {g['d90_reached_new']} | {fmt_cell(g['d90_ratio_gm'], 3)} |"
    )


_HEAD = ("pairs | explored % base / new | ≥ 95% base / new | new − base, mean (SD) | "
         "up / down | Wilcoxon p | reached 90% base / new | d90 new / base (geo. mean) |")


def markdown(doc: dict[str, Any], base_text: str, new_text: str) -> str:
    lines = [f"BASE: {base_text}", f"NEW: {new_text}", ""]
    lines += ["| method | " + _HEAD, "|" + "---|" * 10]
    lines += [f"| {m} | " + _cells(g) for m, g in doc["methods"].items()]
    lines += ["", "| method | world | " + _HEAD, "|" + "---|" * 11]
    lines += [f"| {g['method']} | {g['world']} | " + _cells(g) for g in doc["worlds"]]
    lines.append("")
    for m, t in doc["farther_than_frontier"].items():
        lines.append(
            f"- {m} drives farther than frontier to 90% (or frontier gets there and it does "
            f"not): base {len(t['base'])} ({', '.join(t['base']) or 'none'}); "
            f"new {len(t['new'])} ({', '.join(t['new']) or 'none'})"
        )
    c = doc["collisions"]
    lines.append(f"- collisions: base {c['base']}, new {c['new']}")
    s = doc["settings"]
    if s["pairs_checked"]:
        keys = "; ".join(f"{k}: {', '.join(v['values'])} ({v['pairs']} pairs)"
                         for k, v in s["keys"].items()) or "none"
        lines.append(f"- scenario keys that differ ({s['pairs_checked']} pairs with both "
                     f"summaries): {keys}")
    else:
        lines.append("- scenario keys: not checked (no pair has both runs' summary.json)")
    commits = s["commits"]
    if commits["base"] or commits["new"]:
        lines.append(f"- commits: base {', '.join(commits['base']) or '?'}; "
                     f"new {', '.join(commits['new']) or '?'}")
    if doc["only_base"] or doc["only_new"]:
        lines.append(f"- not paired: {len(doc['only_base'])} runs in BASE only, "
                     f"{len(doc['only_new'])} in NEW only")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    try:
        base = read_side("BASE", args.base)
        new = read_side("NEW", args.new)
        doc = compare(base, new)
    except SourceError as e:
        fail("bench paired", str(e))
    text = markdown(doc, args.base, args.new)
    print(text)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    written = [out / "paired.md", out / "paired.json"]
    written[0].write_text(text + "\n")
    written[1].write_text(json.dumps({"base": args.base, "new": args.new, **doc}, indent=2) + "\n")
    print(wrote_line(written))
    return 0
