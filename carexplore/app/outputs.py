"""The files of one run: its folder, the timing and trajectory CSVs, the summary, the final map.

A run folder `out_dir/<scenario>_<method>_seed<N>/` holds (file names and columns are a user
contract):

- `timing.csv`      `sim_time_s,method,locations,beams,seconds,us_per_location,us_per_beam`,
                    one row per timed MI evaluation;
- `trajectory.csv`  `sim_time_s,x_m,y_m,yaw_rad,path_length_m,entropy,explored_fraction,
                    collisions`;
- `summary.json`    the run's summary with its `provenance` (non-finite numbers are written as
                    null);
- `final_map.npz`   `prob (ny, nx)`, `origin_xy_m (2,)`, `resolution_m ()`, optional
                    `walls (S, 2, 2)`;
- `recording.rrd`   the rerun recording (`carexplore.app.recording`).

The CSV logs flush every row, so an interrupted run leaves readable files; the summary and the
map are written to a temporary file and renamed, so a reader never sees half a file. Every file
gets mode 0666 less the umask; simulated times are written rounded to 1 µs (`sim_time`), so a
sum of 0.05 s steps reads 180.0, not 180.00000000000668.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
import secrets
import shutil
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np
from numpy.typing import ArrayLike

from carexplore.errors import UserError

TIMING_COLUMNS = (
    "sim_time_s",
    "method",
    "locations",
    "beams",
    "seconds",
    "us_per_location",
    "us_per_beam",
    "mi_seconds",  # [s] the MI stage alone (us_per_* above: the whole pipeline)
    "mi_beams",  # beams whose MI was evaluated (the counted ones)
)
_TIMING_COLUMNS_V1 = TIMING_COLUMNS[:7]  # before mi_seconds / mi_beams: still readable
TRAJECTORY_COLUMNS = (
    "sim_time_s",
    "x_m",
    "y_m",
    "yaw_rad",
    "path_length_m",
    "entropy",
    "explored_fraction",
    "collisions",
)

# A folder-name part: anything printable but path separators (scenario names come from file stems).
_NAME_RE = re.compile(r"^[^/\\\x00-\x1f\x7f]+$")


# -- run folder ---------------------------------------------------------------------------------


def make_run_dir(
    out_dir: Path, scenario: str, method: str, seed: int, *, force: bool = False
) -> Path:
    """Create `out_dir/<scenario>_<method>_seed<N>/` and return it.

    An existing folder is never overwritten silently: the new run gets the first free suffix
    (`..._seed3-2`, `-3`, ...). With `force=True` the old folder is emptied and reused instead.
    """
    for what, value in (("scenario", scenario), ("method", method)):
        if not isinstance(value, str) or not _NAME_RE.match(value) or value in (".", ".."):
            raise ValueError(
                f"{what}: {value!r} cannot name a folder; use a name without '/', '\\' or "
                "control characters"
            )
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed: expected an integer, got {seed!r}")
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise UserError(f"output folder {out_dir} is a file; pass a folder path")
    return claim_folder(out_dir, f"{scenario}_{method}_seed{int(seed)}", force=force)


def claim_folder(parent: Path, name: str, *, force: bool = False) -> Path:
    """Create and return `parent/name`; if it exists, the first free `name-2`, `name-3`, ...
    (the suffix rule of run, comparison and sweep folders: nothing is replaced silently). With
    `force=True` an existing `parent/name` is emptied and reused instead."""
    parent = Path(parent)
    parent.mkdir(parents=True, exist_ok=True)
    if force:
        folder = parent / name
        if folder.is_dir() and not folder.is_symlink():
            shutil.rmtree(folder)
        elif folder.exists() or folder.is_symlink():
            folder.unlink()
        folder.mkdir()
        return folder
    # mkdir(exist_ok=False) claims a name atomically, so two runs started together never share
    # a folder.
    n = 1
    while True:
        folder = parent / (name if n == 1 else f"{name}-{n}")
        try:
            folder.mkdir()
            return folder
        except FileExistsError:
            n += 1


# -- CSV logs -----------------------------------------------------------------------------------


class _CsvLog:
    """A CSV file written row by row, flushed after each row."""

    columns: tuple[str, ...] = ()

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._file: IO[str] | None = open(self.path, "w", newline="", encoding="utf-8")  # noqa: SIM115
        self._writer = csv.writer(self._file)
        self._row(self.columns)

    def _row(self, values: tuple[Any, ...] | list[Any]) -> None:
        if self._file is None:
            raise ValueError(f"{self.path.name} is closed; write before close()")
        self._writer.writerow(values)
        self._file.flush()

    def close(self) -> None:
        """Close the file; idempotent."""
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> _CsvLog:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


# Simulated times are sums of control steps; rounding to 1 µs writes 49.95 instead of
# 49.9499999999993 (the step is far coarser, so nothing is lost).
SIM_TIME_DECIMALS = 6


def sim_time(t_s: float) -> float:
    """A simulated time as written to files: rounded to `SIM_TIME_DECIMALS` decimals."""
    return round(float(t_s), SIM_TIME_DECIMALS)


def _per_unit_us(seconds: float, count: float) -> float:
    """Microseconds per unit, NaN when there are no units."""
    return 1e6 * seconds / count if count > 0 else math.nan


class TimingLog(_CsvLog):
    """`timing.csv`: one row per timed MI evaluation of `locations` poses and `beams` beams.

    `seconds` and the us_per_* columns are the whole scoring pipeline (traversal of every beam,
    independence walk, MI of the counted beams); `mi_seconds` is the MI stage alone, over the
    `mi_beams` beams whose MI was evaluated."""

    columns = TIMING_COLUMNS

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        self._totals: dict[str, list[float]] = {}  # method -> [seconds, locations, beams]

    def write(
        self,
        sim_time_s: float,
        method: str,
        locations: int,
        beams: int,
        seconds: float,
        mi_seconds: float = math.nan,
        mi_beams: int = 0,
    ) -> None:
        """Append one row; us_per_location and us_per_beam are computed here (NaN for 0)."""
        if locations < 0 or beams < 0 or mi_beams < 0 or not seconds >= 0.0:
            raise ValueError(
                f"timing row: locations, beams, mi_beams and seconds must be >= 0, got "
                f"{locations!r}, {beams!r}, {mi_beams!r}, {seconds!r}"
            )
        if mi_seconds < 0.0:
            raise ValueError(f"timing row: mi_seconds must be >= 0, got {mi_seconds!r}")
        seconds = float(seconds)
        self._row(
            [
                sim_time(sim_time_s),
                method,
                int(locations),
                int(beams),
                seconds,
                _per_unit_us(seconds, locations),
                _per_unit_us(seconds, beams),
                float(mi_seconds),
                int(mi_beams),
            ]
        )
        tot = self._totals.setdefault(method, [0.0, 0, 0])
        tot[0] += seconds
        tot[1] += int(locations)
        tot[2] += int(beams)

    def means(self) -> dict[str, tuple[float, float]]:
        """method -> (us_per_location, us_per_beam) as total seconds / total count."""
        return {m: timing_means(s, n_loc, n_beam) for m, (s, n_loc, n_beam) in self._totals.items()}


def timing_means(seconds: float, locations: float, beams: float) -> tuple[float, float]:
    """(us per location, us per beam) of totals; NaN where the count is 0."""
    return _per_unit_us(seconds, locations), _per_unit_us(seconds, beams)


class TrajectoryLog(_CsvLog):
    """`trajectory.csv`: the robot's state at each logged instant."""

    columns = TRAJECTORY_COLUMNS

    def write(
        self,
        sim_time_s: float,
        x_m: float,
        y_m: float,
        yaw_rad: float,
        path_length_m: float,
        entropy: float,
        explored_fraction: float,
        collisions: int,
    ) -> None:
        """Append one row (entropy in nats)."""
        self._row(
            [
                sim_time(sim_time_s),
                float(x_m),
                float(y_m),
                float(yaw_rad),
                float(path_length_m),
                float(entropy),
                float(explored_fraction),
                int(collisions),
            ]
        )


def _read_csv(path: Path, columns: tuple[str, ...]) -> list[dict[str, str]]:
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            if reader.fieldnames is None or tuple(reader.fieldnames) != columns:
                raise UserError(
                    f"{path}: expected the header {','.join(columns)}, got "
                    f"{','.join(reader.fieldnames or [])!r}"
                )
            # A run killed mid-write can leave a last partial line: drop rows missing fields.
            return [r for r in reader if None not in r.values() and None not in r]
    except FileNotFoundError:
        raise UserError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise UserError(f"{path}: cannot read it ({exc})") from None


def _column(rows: list[dict[str, str]], name: str, path: Path, conv: Callable[[str], Any]) -> Any:
    try:
        return [conv(r[name]) for r in rows]
    except ValueError as exc:
        raise UserError(f"{path}: bad value in column {name} ({exc})") from None


def read_timing(path: Path) -> dict[str, dict[str, float]]:
    """Totals of `timing.csv` per method: rows, locations, beams, seconds, us_per_location,
    us_per_beam (the two means as total seconds / total count), and mi_seconds, mi_beams,
    mi_only_us_per_beam (NaN in files written before those columns)."""
    try:
        rows = _read_csv(path, TIMING_COLUMNS)
    except UserError as exc:
        try:
            rows = _read_csv(path, _TIMING_COLUMNS_V1)
        except UserError:
            raise exc from None
        for r in rows:
            r.update(mi_seconds="nan", mi_beams="0")
    methods = _column(rows, "method", path, str)
    locations = _column(rows, "locations", path, int)
    beams = _column(rows, "beams", path, int)
    seconds = _column(rows, "seconds", path, float)
    mi_seconds = _column(rows, "mi_seconds", path, float)
    mi_beams = _column(rows, "mi_beams", path, int)
    out: dict[str, dict[str, float]] = {}
    for m, n_loc, n_beam, s, ms, mb in zip(
        methods, locations, beams, seconds, mi_seconds, mi_beams, strict=True
    ):
        t = out.setdefault(
            m,
            {"rows": 0, "locations": 0, "beams": 0, "seconds": 0.0, "mi_seconds": 0.0,
             "mi_beams": 0},
        )  # fmt: skip
        t["rows"] += 1
        t["locations"] += n_loc
        t["beams"] += n_beam
        t["seconds"] += s
        t["mi_seconds"] += ms
        t["mi_beams"] += mb
    for t in out.values():
        t["us_per_location"], t["us_per_beam"] = timing_means(
            t["seconds"], t["locations"], t["beams"]
        )
        t["mi_only_us_per_beam"] = _per_unit_us(t["mi_seconds"], t["mi_beams"])
    return out


def read_trajectory(path: Path) -> dict[str, np.ndarray]:
    """`trajectory.csv` as one float array per column (collisions as int64)."""
    rows = _read_csv(path, TRAJECTORY_COLUMNS)
    out = {
        c: np.asarray(_column(rows, c, path, float), dtype=np.float64) for c in TRAJECTORY_COLUMNS
    }
    out["collisions"] = out["collisions"].astype(np.int64)
    return out


# -- atomic writes ------------------------------------------------------------------------------


@contextmanager
def _atomic(path: Path, mode: str) -> Iterator[IO[Any]]:
    """Write to a temporary file beside `path`, then rename it over `path` (os.replace).

    The file is created with mode 0666 less the umask, like every other file a run writes
    (`tempfile.mkstemp` would give 0600).
    """
    path = Path(path)
    tmp = path.parent / f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp"
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, mode) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _jsonable(obj: Any) -> Any:
    """numpy scalars/arrays, tuples, paths -> JSON types; non-finite floats -> None."""
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        return _jsonable(obj.item())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, (str, int, bool)) or obj is None:
        return obj
    if isinstance(obj, Path):
        return str(obj)
    raise ValueError(f"summary: value {obj!r} of type {type(obj).__name__} is not JSON-able")


SCHEMA_VERSION = 2  # of summary.json / comparison.json; raised whenever a field changes meaning
_LIBRARIES = ("numpy", "numba", "ompl", "pymunk", "rerun-sdk", "scipy")


def _git_commit() -> str | None:
    """The checkout's commit (with "-dirty" if it has uncommitted changes), None outside git."""
    import subprocess

    root = Path(__file__).resolve().parent.parent.parent
    if not (root / ".git").exists():
        return None
    try:
        sha = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return sha + ("-dirty" if dirty else "")


def _scenario_doc(scenario: Any) -> dict[str, Any]:
    """The fully resolved scenario: every section with its defaults (radians, SI units)."""
    import dataclasses

    doc = {}
    for f in dataclasses.fields(scenario):
        v = getattr(scenario, f.name)
        if f.name == "walls":
            doc["walls"] = [np.asarray(w).tolist() for w in v]
        elif dataclasses.is_dataclass(v):
            doc[f.name] = dataclasses.asdict(v)
        else:
            doc[f.name] = v
    return doc


def provenance(scenario: Any = None) -> dict[str, Any]:
    """What produced a result: schema and package versions, the git commit when run from a
    checkout, the versions of the libraries that shape the numbers, and the resolved scenario."""
    from importlib import metadata

    import carexplore

    libs = {}
    for name in _LIBRARIES:
        try:
            libs[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            libs[name] = None
    doc: dict[str, Any] = {
        "schema_version": SCHEMA_VERSION,
        "carexplore_version": carexplore.__version__,
        "git_commit": _git_commit(),
        "libraries": libs,
    }
    if scenario is not None:
        doc["scenario"] = _scenario_doc(scenario)
    return doc


def write_json(path: Path, doc: Mapping[str, Any]) -> None:
    """Write `doc` as strict JSON, atomically: numpy values converted, NaN/inf written as null
    (every JSON file the project writes goes through here)."""
    text = json.dumps(_jsonable(doc), indent=2, allow_nan=False) + "\n"
    with _atomic(Path(path), "w") as f:
        f.write(text)


def write_summary(path: Path, summary: Mapping[str, Any]) -> None:
    """Write a run's `summary.json` (`write_json`)."""
    write_json(path, summary)


def read_summary(path: Path) -> dict[str, Any]:
    """Read a `summary.json`; a missing or malformed file is a UserError naming it."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UserError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UserError(f"{path}: not a readable JSON summary ({exc})") from None
    if not isinstance(doc, dict):
        raise UserError(f"{path}: expected a JSON object, got {type(doc).__name__}")
    return doc


# -- final map ----------------------------------------------------------------------------------


def save_map(
    path: Path,
    prob: np.ndarray,
    origin_xy_m: ArrayLike,
    resolution_m: float,
    *,
    walls: np.ndarray | None = None,
) -> None:
    """Write `final_map.npz` (compressed, atomically): prob (ny, nx), origin, cell size, walls."""
    p = np.asarray(prob, dtype=np.float64)
    if p.ndim != 2:
        raise ValueError(f"prob: expected an (ny, nx) grid, got shape {p.shape}")
    origin = np.asarray(origin_xy_m, dtype=np.float64).reshape(-1)
    if origin.shape != (2,):
        raise ValueError(f"origin_xy_m: expected (x0, y0), got {origin_xy_m!r}")
    if not float(resolution_m) > 0.0:
        raise ValueError(f"resolution_m: must be > 0, got {resolution_m!r}")
    arrays = {"prob": p, "origin_xy_m": origin, "resolution_m": np.float64(resolution_m)}
    if walls is not None:
        w = np.asarray(walls, dtype=np.float64)
        if w.ndim != 3 or w.shape[1:] != (2, 2):
            raise ValueError(f"walls: expected (S, 2, 2) segments, got shape {w.shape}")
        arrays["walls"] = w
    with _atomic(Path(path), "wb") as f:
        np.savez_compressed(f, **arrays)


def load_map(path: Path) -> dict[str, Any]:
    """Read `final_map.npz`: {"prob", "origin_xy_m", "resolution_m" (float), "walls" (or None)}."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            out: dict[str, Any] = {
                "prob": z["prob"],
                "origin_xy_m": z["origin_xy_m"],
                "resolution_m": float(z["resolution_m"]),
                "walls": z["walls"] if "walls" in z.files else None,
            }
    except FileNotFoundError:
        raise UserError(f"{path}: file not found") from None
    except KeyError as exc:
        raise UserError(f"{path}: missing array {exc} (prob, origin_xy_m, resolution_m)") from None
    except (OSError, ValueError, EOFError) as exc:
        raise UserError(f"{path}: not a readable map file ({exc})") from None
    if out["prob"].ndim != 2 or out["origin_xy_m"].shape != (2,):
        raise UserError(f"{path}: prob must be (ny, nx) and origin_xy_m (2,)")
    return out
