"""Sweeps over worlds: every world x method x trial as one task set, on the pool or on Ray.

`run.py lab,office,warehouse --method approx-fsmi,frontier --trials 3 --workers 2` writes

- `DIR/<world>_comparison/` per world, as a single comparison would (`comparison.write_comparison`);
- `DIR/sweep.json`: {"status", "missing", "seeds", "worlds": {W: {"comparison": folder,
  "methods": {M: the per-method fields of comparison.json}}}, "provenance"};
- `DIR/sweep.md`: one table, worlds (one row per world and statistic) by methods, best per row
  in bold.

Trial i of every world and method uses seed SEED + i. A second sweep into the same DIR writes
`sweep-2.json` / `sweep-2.md` and `<world>_comparison-2/` (the run folders' suffix rule) unless
`force`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from carexplore.app import outputs
from carexplore.app.comparison import (
    Outcome,
    execute,
    missing_list,
    output_folder,
    trial_specs,
    write_comparison,
)
from carexplore.errors import UserError

# (label, key, which is best) of the rows of sweep.md; best None: not ranked. Path length is not
# ranked: it is comparable only at equal coverage (see each world's comparison.md).
ROWS: tuple[tuple[str, str, str | None], ...] = (
    ("explored", "explored_fraction", "max"),
    ("t90 [s]", "t90_s", "min"),
    ("d90 [m]", "d90_m", "min"),
    ("t95 [s]", "t95_s", "min"),
    ("d95 [m]", "d95_m", "min"),
    ("path length [m]", "path_length_m", None),
    ("collisions", "collisions", "min"),
    ("recoveries", "recoveries", "min"),
    ("stop reasons", "stop_reasons", None),
)


def _free_name(folder: Path, stem: str, force: bool) -> str:
    """`stem`, or the first `stem-N` for which neither .json nor .md exists (unless force)."""
    n = 1
    while True:
        name = stem if n == 1 else f"{stem}-{n}"
        if force or not any((folder / f"{name}{ext}").exists() for ext in (".json", ".md")):
            return name
        n += 1


def _cell(entry: dict[str, Any], key: str, n: int) -> tuple[str, float | None]:
    """(text, value to rank) of one statistic of one method."""
    if key == "stop_reasons":
        return ", ".join(f"{r}: {c}" for r, c in entry[key].items()) or "-", None
    d = entry.get(key)
    if not d or d.get("mean") is None:
        return "-", None
    digits = 3 if key == "explored_fraction" else 1 if key.startswith("t") else 2
    text = f"{d['mean']:.{digits}f} ± {d['std']:.{digits}f}"
    if "reached" in d:
        text += f" ({d['reached']}/{n})"
    return text, d["mean"]


def markdown(doc: dict[str, Any]) -> str:
    """sweep.md: worlds as rows (one per statistic), methods as columns, best per row bold."""
    methods = doc["methods"]
    lines = ["# Sweep over worlds", ""]
    if doc["status"] == "partial":
        lines += [
            f"**Partial**: {len(doc['missing'])} trial(s) did not finish "
            f"({'; '.join(m['trial'] for m in doc['missing'])}).",
            "",
        ]
    lines += [
        f"Seeds {doc['seeds']} for every world and method; mean ± std over trials, coverage "
        "times and distances over the trials that reached the level (reached/trials). Best per "
        "row in bold (coverage rows: among the methods that reached the level in the most "
        "trials); path length is not ranked (comparable only at equal coverage: see each "
        "world's comparison.md).",
        "",
        "| world | statistic | " + " | ".join(methods) + " |",
        "| --- | --- | " + " | ".join("---" for _ in methods) + " |",
    ]
    for world, w in doc["worlds"].items():
        for label, key, best in ROWS:
            if key == "recoveries" and not any(key in e for e in w["methods"].values()):
                continue
            cells = [_cell(w["methods"][m], key, len(w["methods"][m]["trials"])) for m in methods]
            # A coverage level: rank only the methods that reached it in the most trials (a mean
            # over fewer, luckier trials is not better).
            reached = [(w["methods"][m].get(key) or {}).get("reached") for m in methods]
            dropped = False
            if any(r is not None for r in reached):
                most = max(r or 0 for r in reached)
                dropped = any(
                    v is not None and r != most for (_, v), r in zip(cells, reached, strict=True)
                )
                cells = [
                    (t, v if r == most else None) for (t, v), r in zip(cells, reached, strict=True)
                ]
            ranked = [v for _, v in cells if v is not None]
            top = None
            if best and ranked and (len(set(ranked)) > 1 or (dropped and len(ranked) == 1)):
                top = max(ranked) if best == "max" else min(ranked)
            texts = [f"**{t}**" if v is not None and v == top else t for t, v in cells]
            lines.append(f"| {world} | {label} | " + " | ".join(texts) + " |")
    lines.append("")
    return "\n".join(lines)


def run_sweep(
    worlds: Sequence[str],
    methods: Sequence[str],
    trials: int,
    seed: int,
    out_dir: str,
    *,
    workers: int = 1,
    ray_address: str | None = None,
    progress: Callable[[dict[str, Any]], None] | None = None,
    worker_recording_dir: str | None = None,
    **common: Any,
) -> Outcome:
    """Run every world x method x trial as one task set, then write the per-world comparisons,
    sweep.json and sweep.md (status "partial" with the missing trials when some did not end)."""
    from carexplore.sim.scenario import load_scenario, name_clash, with_settings

    settings = common.get("settings", ())
    # every world checked before any run
    scenarios = {w: with_settings(load_scenario(w), settings) for w in worlds}
    clash = name_clash(list(worlds), scenarios)  # the list as given: "lab,lab" is lab twice
    if clash is not None:
        name, ws, same_file = clash
        if same_file:
            raise UserError(f"SCENARIO names a world twice ({', '.join(ws)}); list each once")
        raise UserError(
            f"SCENARIO: {', '.join(ws)} are all named {name!r}, so their run folders, "
            "comparisons and sweep rows would collide; rename the files, or give each a "
            "world TOML with its own `name` and `[world] map = ...`")
    specs = [s for w in worlds for s in trial_specs(w, methods, trials, seed, out_dir, **common)]
    res, reasons = execute(
        specs,
        workers=workers,
        ray_address=ray_address,
        progress=progress,
        worker_recording_dir=worker_recording_dir,
    )
    force = bool(common.get("force", False))
    missing = missing_list(res, reasons)
    seeds = [seed + i for i in range(trials)]
    status = "partial" if missing or res.interrupted else "completed"
    out = Path(out_dir)
    doc: dict[str, Any] = {
        "status": status,
        "interrupted": res.interrupted,
        "missing": missing,
        "seeds": seeds,
        "methods": list(methods),
        "worlds": {},
    }
    folders = {}
    for w, sc in scenarios.items():
        folder = output_folder(out, f"{sc.name}_comparison", force=force)
        folders[sc.name] = folder
        mine = [s for s in res.summaries if s["scenario"] == sc.name]
        comp = write_comparison(
            folder,
            mine,
            methods,
            sc,
            seeds,
            [m for m in missing if m["scenario"] == w],
            res.interrupted,
        )
        doc["worlds"][sc.name] = {
            "comparison": str(folder),
            "status": comp["status"],
            "methods": comp["methods"],
            "relative": comp["relative"],
        }
    doc["provenance"] = {
        **outputs.provenance(),
        "scenarios": {sc.name: outputs.provenance(sc)["scenario"] for sc in scenarios.values()},
    }
    stem = _free_name(out, "sweep", force)
    outputs.write_json(out / f"{stem}.json", doc)
    (out / f"{stem}.md").write_text(markdown(doc))
    return Outcome(out / f"{stem}.json", status, missing, res.interrupted, folders)
