"""RRT* exploration trees in a Reeds-Shepp state space (§VI.C) — the project's only OMPL importer.

The car plans with RRT* [20] using Reeds-Shepp curves [21] as the steering function. There is no
goal: the tree grows from the car's pose until it holds `PlannerConfig.node_limit` vertices (or
`max_iterations` RRT* iterations, or the stall rule; `max_time_s` is only a wall-clock safety
net, counted when it ends a growth), then the whole tree is extracted and every root-to-vertex
path is a candidate that the MI scorer rates at `MIConfig.pose_spacing_m` intervals along its arc
length.

Sampling. RRT* draws its samples uniformly over the whole grid, unknown space included: on a
large, mostly unknown map about 1% of them add a vertex. Sampling only the known-free cells'
box grew the trees in fewer iterations but lost coverage (docs/exploration-log.md, "After
35e9fb8"), so the whole grid stays. With `PlannerConfig.attractor_bias` a fraction of the
samples is drawn from given poses instead (OMPL's goal bias).

Validity. A pose is valid when the car's body box inflated by `PlannerConfig.margin_m` (a disk of
`radius_m + margin_m` for the ground robot) lies on known-free cells; unknown space is not free,
so the car never plans into a wall it has not seen. The box is covered by `_N_CIRCLES` disks along
the body axis and each disk is tested on a clearance map (Euclidean distance transform of the free
mask, split into `_SUBCELLS` x `_SUBCELLS` sub-cells per cell) computed once per `grow` call. The
test is conservative by one sub-cell diagonal (half a diagonal for looking up the sub-cell that
holds the disk centre, half for the extent of the nearest blocked sub-cell; blocked sub-cells
tile the blocked cells exactly), so a valid pose has every cell that its inflated box touches
free. RRT* checks its motions every `check_resolution_m` of arc length with disks widened by the
distance a disk can move in half a step (`Planner.sweep_allowance_m`), so the whole continuous
curve is clear; after extraction every edge is re-checked with the plain rule at that step,
with its cusps and its samples (a vertex that fails is dropped with its subtree; counted in
`GrowStats.pruned`).
The robot's own footprint at the start counts as free when the map has not seen it (the lidar
is blind behind the car), cells known occupied excepted; `is_valid_path` exempts a path's first
pose the same way.

Reproducibility. OMPL seeds every random generator it creates from one global seed generator.
`ou.RNG.setSeed` reseeds that generator even after generators exist (it logs an error that we
silence, because the message is about generators that already exist and we create all of ours
afterwards). `Planner.grow` therefore reseeds with `seed` and then builds a fresh space,
SpaceInformation, problem and planner, so the same (grid, start pose, seed, configuration) gives
the same tree in any process and in any order of calls, under any load, provided growth ends on
the node limit, the iteration cap or the stall rule rather than on the wall-clock safety net.

ompl 2.0.x nanobind sharp edges handled here: the validity checker returns a Python `bool`;
`pdef.getStartState(0)` is never called; each extraction uses a fresh `ob.PlannerData`; the
validity-checking resolution is set before `si.setup()`; every OMPL object holding a Python
callback is local to `grow`, so none is alive at interpreter exit ("leaked" warnings).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou
from scipy import ndimage as ndi

from carexplore.config import PlannerConfig, Pose2, RobotConfig, Scenario
from carexplore.mapping.grid import check_mask_args
from carexplore.plan.footprint import (
    Footprint,
    _assume_free_under,
    _box_gaps,
    _check_grid,
    _check_poses,
    _disk_need_m,
    box_clearance,
    footprint,
)
from carexplore.plan.tree import Tree, bfs_renumber, children_csr
from carexplore.plan.turn import k_turn, turn_window_poses

ou.setLogLevel(ou.LOG_WARN)

_OMPL_SEED_MOD = 2**32 - 1  # OMPL seeds are uint32 and 0 is refused: seed -> seed % MOD + 1
_STALL_ITERATIONS = 2000  # RRT* iterations without a new vertex before growth gives up
# OMPL's rope shortcutting has no termination condition of its own, and on one tree path of the
# unseen office (approx-fsmi, seed 0, 34.4 s, at 5f6c87d) it ran for over 5 minutes of validity
# checks without returning. Past this many checks the shortcut is dropped (`Planner.rope_caps`).
_ROPE_MAX_CHECKS = 400_000
# `Planner.escape`: targets every _ESCAPE_STEP_M [m] within _ESCAPE_REACH_M [m] of the car, at
# its heading and these offsets [rad]; at most _ESCAPE_TRIES curves checked, none longer than
# _ESCAPE_DETOUR x the reach
_ESCAPE_REACH_M = 0.6
_ESCAPE_STEP_M = 0.05
_ESCAPE_YAWS_RAD = np.radians([0, -15, 15, -30, 30, -45, 45, -60, 60, -90, 90])
_ESCAPE_TRIES = 400
_ESCAPE_DETOUR = 2.0
# [m] `Planner.escape` checks its curve this often (a corner moves 0.005 m between poses), and
# keeps the body this far from cells that are not free (the lidar's range noise, sigma)
_ESCAPE_CHECK_M = 0.01
_ESCAPE_CLEAR_M = 0.03
# Halvings of the two-step bracket holding a gear change: the cusp is located to 1/1000 of a
# step (0.05 mm at the 0.05 m check step, on 0.05 m cells). 24 halvings (~1e-7 of an edge) were
# 60% of the tree assembly's OMPL calls.
_CUSP_BISECTIONS = 11


@dataclass(frozen=True)
class GrowStats:
    """What the last `grow` call did (for benchmarks and logs)."""

    vertices: int  # vertices in the returned tree
    iterations: int  # RRT* iterations (samples drawn)
    rounds: int  # solve() calls needed to reach the node limit
    validity_calls: int  # Python validity-checker calls made by OMPL
    solve_s: float  # [s] wall time inside RRT* (validity calls included)
    extract_s: float  # [s] wall time extracting, re-checking and sampling the tree
    pruned: int  # vertices dropped because the dense re-check failed (expected 0)
    start_assumed_free: bool  # the start pose was invalid and its footprint was taken as free
    hit_time_cap: bool  # growth ended on max_time_s, not on node_limit (then not reproducible)
    stalled: bool  # growth ended after _STALL_ITERATIONS iterations added no vertex (boxed in)


# -- clearance grids and the validity callback (footprint geometry: plan.footprint) ------------


# Each map cell is split into this many sub-cells per axis for the clearance test: the test's
# slack (one diagonal of the cells it looks up) shrinks from 0.071 to 0.035 m at 0.05 m cells.
# With `footprint._N_CIRCLES` = 5 (disk radius 0.210 m, was 0.227 m with 3) a disk centre needs
# 0.246 m of clearance instead of 0.298 m (the car's half-width is 0.15 m, 0.20 m with the
# margin). At 0.298 m a 1.1 m doorway with 5 cm posts 0.6 m before it left a disk-centre channel
# about one cell wide: on an unseen apartment map no tree entered it, and the fifth of the map
# behind it stayed unseen (approx-fsmi 79.8% at 180 s; 99.9%, "explored" at 133 s, with both).
_SUBCELLS = 2


@dataclass(frozen=True)
class _OkGrid:
    """Cells where a footprint disk may be centred, on the free mask padded by blocked cells so
    every disk near the map edge sees the outside as blocked."""

    ok: NDArray[np.bool_]  # (ny+2pad, nx+2pad)
    x0: float  # [m] padded origin
    y0: float
    res: float  # [m]


def _ok_grids(
    free: NDArray[np.bool_],
    origin: NDArray[np.float64],
    res: float,
    fp: Footprint,
    extras_m: tuple[float, ...],
    window: tuple[slice, slice] | None = None,
) -> list[_OkGrid]:
    """One `_OkGrid` per extra clearance in `extras_m`, from one distance transform on the
    mask split into `_SUBCELLS` x `_SUBCELLS` sub-cells per cell: ok[sub-cell] =
    clearance(sub-cell centre) >= `_disk_need_m` at the sub-cell size, clearance = distance to
    the nearest not-free sub-cell centre [m] (scipy's exact Euclidean distance transform).

    With `window` (map rows, columns from `_window`) the transform runs on that window and
    its padding only, and ok is False elsewhere: right for the poses the window was made for.
    The grid keeps the whole map's frame either way, so a point falls in the same cell (a
    window with its own origin moved cell edges by float rounding)."""
    sub = res / _SUBCELLS  # [m]
    needs = [_disk_need_m(fp, sub, e) for e in extras_m]
    pad = int(math.ceil(max(needs) / res)) + 1
    padded = np.zeros((free.shape[0] + 2 * pad, free.shape[1] + 2 * pad), dtype=bool)
    padded[pad:-pad, pad:-pad] = free
    x0 = float(origin[0]) - pad * res
    y0 = float(origin[1]) - pad * res
    if window is None:
        r0, r1, c0, c1 = 0, padded.shape[0], 0, padded.shape[1]
    else:  # in padded cells: the window and the padding on either side of it
        r0, r1 = window[0].start, window[0].stop + 2 * pad
        c0, c1 = window[1].start, window[1].stop + 2 * pad
    # Sub-cells tile each map cell exactly, so the test's slack is one *sub*-cell diagonal.
    fine = padded[r0:r1, c0:c1].repeat(_SUBCELLS, axis=0).repeat(_SUBCELLS, axis=1)
    clearance = ndi.distance_transform_edt(fine) * sub  # [m], 0 on blocked sub-cells
    out = []
    for need in needs:
        if window is None:
            ok = clearance >= need
        else:
            ok = np.zeros((padded.shape[0] * _SUBCELLS, padded.shape[1] * _SUBCELLS), bool)
            ok[r0 * _SUBCELLS : r1 * _SUBCELLS, c0 * _SUBCELLS : c1 * _SUBCELLS] = (
                clearance >= need
            )
        out.append(_OkGrid(ok, x0, y0, float(sub)))
    return out


def _ok_grid(
    free: NDArray[np.bool_],
    origin: NDArray[np.float64],
    res: float,
    fp: Footprint,
    window: tuple[slice, slice] | None = None,
) -> _OkGrid:
    """The validity rule's grid (no extra clearance), on `window` only if given."""
    return _ok_grids(free, origin, res, fp, (0.0,), window)[0]


def _window(
    free: NDArray[np.bool_],
    origin: NDArray[np.float64],
    res: float,
    poses: NDArray[np.float64],
    fp: Footprint,
    pad_m: float = 0.0,
) -> tuple[slice, slice]:
    """The rows and columns of the map that decide `poses`' validity: every cell within a
    disk's clearance need (plus two cells, plus `pad_m`) of one of their disk centres, clipped
    to the map.
    The validity rule on that window gives every pose the verdict it gets on the whole map: a
    blocked cell within the need of a disk centre lies inside it, and the window's edge lies
    beyond the need (the transform overrates clearance only near that edge). The loop checks
    the path it follows at every scan; a distance transform of the whole of a 30 m map each
    time was a third of a corridor run's wall time."""
    c = np.cos(poses[:, 2])
    s = np.sin(poses[:, 2])
    xs = np.concatenate([poses[:, 0] + off * c for off in fp.offsets_m])
    ys = np.concatenate([poses[:, 1] + off * s for off in fp.offsets_m])
    margin = _disk_need_m(fp, res, 0.0) + 2.0 * res + pad_m  # [m] (the whole-cell need is larger)
    ny, nx = free.shape
    ix0 = min(max(int(math.floor((xs.min() - margin - origin[0]) / res)), 0), nx)
    ix1 = min(max(int(math.ceil((xs.max() + margin - origin[0]) / res)) + 1, 0), nx)
    iy0 = min(max(int(math.floor((ys.min() - margin - origin[1]) / res)), 0), ny)
    iy1 = min(max(int(math.ceil((ys.max() + margin - origin[1]) / res)) + 1, 0), ny)
    if ix1 <= ix0 or iy1 <= iy0:  # every disk off the map: the whole map (all invalid anyway)
        return slice(0, ny), slice(0, nx)
    return slice(iy0, iy1), slice(ix0, ix1)


def _all_valid(
    poses: NDArray[np.float64],
    free: NDArray[np.bool_],
    origin: NDArray[np.float64],
    res: float,
    fp: Footprint,
) -> bool:
    """Every pose valid by the rule on `free` (no start exemption), decided on the window of
    the map that decides them (`_window`)."""
    g = _ok_grid(free, origin, res, fp, _window(free, origin, res, poses, fp))
    return bool(_poses_valid(poses, g, fp).all())


def _poses_valid(poses: NDArray[np.float64], g: _OkGrid, fp: Footprint) -> NDArray[np.bool_]:
    """(K,) bool: every footprint disk of each pose is centred on an ok cell (vectorised twin of
    the OMPL callback in `_make_checker`, same floor-to-cell rule)."""
    ny, nx = g.ok.shape
    c = np.cos(poses[:, 2])
    s = np.sin(poses[:, 2])
    valid = np.ones(len(poses), dtype=bool)
    for off in fp.offsets_m:
        u = (poses[:, 0] + off * c - g.x0) / g.res
        v = (poses[:, 1] + off * s - g.y0) / g.res
        inside = (u >= 0.0) & (v >= 0.0) & (u < nx) & (v < ny)
        iu = np.where(inside, u, 0.0).astype(np.int64)
        iv = np.where(inside, v, 0.0).astype(np.int64)
        valid &= inside & g.ok[iv, iu]
    return valid


def _make_checker(
    g: _OkGrid, fp: Footprint, counter: list[int], limit: int | None = None
) -> Callable[[object], bool]:
    """The OMPL validity callback: plain floats and a flat Python list, no numpy per call (OMPL
    calls it tens of thousands of times per tree). Returns a Python bool (nanobind needs one).
    Past `limit` calls every state is invalid: an OMPL routine with no termination condition of
    its own then finds nothing more to change and returns."""
    ok = g.ok.ravel().tolist()
    ny, nx = g.ok.shape
    nxf, nyf = float(nx), float(ny)
    x0, y0, inv = g.x0, g.y0, 1.0 / g.res
    offsets = fp.offsets_m
    cos, sin = math.cos, math.sin

    cap = math.inf if limit is None else limit

    def is_valid(state: object) -> bool:
        counter[0] += 1
        if counter[0] > cap:
            return False
        x = state.getX()  # type: ignore[attr-defined]
        y = state.getY()  # type: ignore[attr-defined]
        yaw = state.getYaw()  # type: ignore[attr-defined]
        c = cos(yaw)
        s = sin(yaw)
        for off in offsets:
            u = (x + off * c - x0) * inv
            v = (y + off * s - y0) * inv
            if u < 0.0 or v < 0.0 or u >= nxf or v >= nyf or not ok[int(v) * nx + int(u)]:
                return False
        return True

    return is_valid


# -- Reeds-Shepp curves -------------------------------------------------------------------------


def _set(state: object, pose: NDArray[np.float64]) -> None:
    state.setXY(float(pose[0]), float(pose[1]))  # type: ignore[attr-defined]
    state.setYaw(float(pose[2]))  # type: ignore[attr-defined]


def _get(state: object) -> tuple[float, float, float]:
    return state.getX(), state.getY(), state.getYaw()  # type: ignore[attr-defined]


def _grid_bounds(
    free: NDArray[np.bool_], origin: NDArray[np.float64], res: float
) -> tuple[float, float, float, float]:
    """The grid's (xmin, ymin, xmax, ymax) [m]: the planner's state-space bounds."""
    ny, nx = free.shape
    return (
        float(origin[0]), float(origin[1]), float(origin[0] + nx * res),
        float(origin[1] + ny * res),
    )


def _rs_space(turning_radius_m: float, bounds: tuple[float, float, float, float]) -> object:
    """OMPL's Reeds-Shepp state space on the (xmin, ymin, xmax, ymax) rectangle [m]."""
    space = ob.ReedsSheppStateSpace(turning_radius_m)
    b = ob.RealVectorBounds(2)
    b.setLow(0, bounds[0])
    b.setLow(1, bounds[1])
    b.setHigh(0, bounds[2])
    b.setHigh(1, bounds[3])
    space.setBounds(b)
    return space


class _Curves:
    """Reeds-Shepp distance and interpolation on OMPL's space (no callbacks held)."""

    def __init__(self, turning_radius_m: float, bounds: tuple[float, float, float, float]):
        self.space = _rs_space(turning_radius_m, bounds)
        self.si = ob.SpaceInformation(self.space)
        self.a = self.si.allocState()
        self.b = self.si.allocState()
        self.out = self.si.allocState()

    def distance(self, a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
        _set(self.a, a)
        _set(self.b, b)
        return float(self.space.distance(self.a, self.b))

    def _at(self, t: float) -> tuple[float, float, float]:
        self.space.interpolate(self.a, self.b, t, self.out)
        return _get(self.out)

    def _gear_at(self, t: float, dt: float) -> int:
        """+1 / -1: direction of motion just after fraction t (just before, at t = 1)."""
        t1, t2 = (t, t + dt) if t + dt <= 1.0 else (t - dt, t)
        p1 = self._at(t1)
        p2 = self._at(t2)
        along = (p2[0] - p1[0]) * math.cos(p1[2]) + (p2[1] - p1[1]) * math.sin(p1[2])
        return 1 if along >= 0.0 else -1

    def edge(
        self, a: NDArray[np.float64], b: NDArray[np.float64], length_m: float, step_m: float
    ) -> tuple[NDArray[np.float64], NDArray[np.int8]]:
        """Poses along the Reeds-Shepp curve a -> b at ceil(length/step) equal steps, ends exact,
        plus the pose of every cusp (gear change) found between them; gears[k] is the direction of
        motion from pose k to pose k+1 (+1 forward, -1 reverse; the last repeats the one before).
        A gear change is found from the sign of the motion along the heading of consecutive
        poses, then located by bisection: OMPL's Python bindings do not expose the path's
        segment lengths."""
        _set(self.a, a)
        _set(self.b, b)
        n = max(1, int(math.ceil(length_m / step_m - 1e-9)))
        ts = [k / n for k in range(n + 1)]
        pts = [tuple(a)] + [self._at(t) for t in ts[1:-1]] + [tuple(b)]
        poses = np.asarray(pts, dtype=np.float64)
        gears = _chord_gears(poses)
        flips = np.flatnonzero(gears[1:-1] != gears[:-2]) if n > 1 else np.empty(0, np.int64)
        if len(flips) == 0:
            return poses, gears
        dt = 1e-7 / max(length_m, 1e-3)
        cusp_t: list[float] = []
        tol_t = 2.0 / n / 2.0**_CUSP_BISECTIONS  # the final bracket's width in t
        for j in flips:  # the cusp lies in segment j or j + 1, so between ts[j] and ts[j+2]
            lo, hi = ts[j], ts[j + 2]
            g_lo = int(gears[j])
            for _ in range(_CUSP_BISECTIONS):
                mid = 0.5 * (lo + hi)
                if self._gear_at(mid, dt) == g_lo:
                    lo = mid
                else:
                    hi = mid
            # a cusp within the bracket's precision of a pose already there adds nothing
            if all(abs(hi - t) > tol_t for t in ts) and all(abs(hi - t) > tol_t for t in cusp_t):
                cusp_t.append(hi)
        if not cusp_t:
            return poses, gears
        # Only the cusp poses are new: interpolating every pose again gave the same values at
        # twice the cost (OMPL's interpolate through Python is most of `_assemble`).
        cusps = np.asarray([self._at(t) for t in cusp_t], dtype=np.float64)
        order = np.argsort(np.concatenate([ts, cusp_t]), kind="stable")
        poses = np.concatenate([poses, cusps])[order]
        return poses, _chord_gears(poses)


def _chord_gears(poses: NDArray[np.float64]) -> NDArray[np.int8]:
    """(K,) int8 direction of motion from each pose to the next: the sign of the chord along the
    mean heading of its ends (on a circular arc the chord is parallel to it)."""
    k = len(poses)
    gears = np.ones(k, dtype=np.int8)
    if k < 2:
        return gears
    d = np.diff(poses[:, :2], axis=0)
    hx = np.cos(poses[:-1, 2]) + np.cos(poses[1:, 2])
    hy = np.sin(poses[:-1, 2]) + np.sin(poses[1:, 2])
    along = d[:, 0] * hx + d[:, 1] * hy
    seg = np.where(along >= 0.0, 1, -1).astype(np.int8)
    gears[:-1] = seg
    gears[-1] = seg[-1]
    return gears


def _check_blocked(
    occupied_mask: NDArray[np.bool_] | None, shape: tuple[int, ...]
) -> NDArray[np.bool_] | None:
    if occupied_mask is None:
        return None
    m = np.asarray(occupied_mask)
    if m.shape != shape or m.dtype != np.bool_:
        raise ValueError(f"occupied_mask: expected a bool array of shape {shape}, got "
                         f"{m.dtype} {m.shape}")
    return m


# -- the planner --------------------------------------------------------------------------------


class Planner:
    """RRT* in a Reeds-Shepp space on the current occupancy grid (§VI.C)."""

    def __init__(self, scenario: Scenario):
        self.robot: RobotConfig = scenario.robot
        self.cfg: PlannerConfig = scenario.planner
        cfg = self.cfg  # PlannerConfig checks its own ranges (node_limit >= 2, ...)
        # The ground robot turns in place; a tiny turning radius makes Reeds-Shepp curves nearly
        # straight segments between headings (the §VI.B robot plans on the grid in ground.py).
        self.turning_radius_m = (
            self.robot.turning_radius_m * cfg.turning_radius_scale
            if self.robot.kind == "car" else 1e-3
        )
        self.footprint = footprint(self.robot, cfg.margin_m)
        self._body = footprint(self.robot, 0.0)  # the bare body, for `body_clear`
        self.rope_caps = 0  # shortcuts dropped at _ROPE_MAX_CHECKS validity checks
        # RRT* checks poses check_resolution_m apart along each curve; a disk centre at offset d
        # moves at most sqrt(1 + (d/rho)^2) per metre of rear-axle arc, so every pose in between
        # (and every sample and cusp) has its disks within this distance of a checked pose's
        # disks. RRT*'s checker widens the disks by it, so the continuous motion is clear.
        d_max = max(abs(o) for o in self.footprint.offsets_m)
        self.sweep_allowance_m = self._moves_m(cfg.check_resolution_m, d_max)
        self._curves = _Curves(self.turning_radius_m, scenario.bounds_m)
        self.last_stats: GrowStats | None = None

    # -- public API ---------------------------------------------------------------------------

    def grow(
        self,
        grid_free_mask: NDArray[np.bool_],
        origin_xy_m: NDArray[np.float64],
        resolution_m: float,
        start_pose: Pose2,
        *,
        seed: int,
        spacing_m: float = 0.2,
        occupied_mask: NDArray[np.bool_] | None = None,
        attractors: NDArray[np.float64] | None = None,
    ) -> Tree:
        """Grow an RRT* tree from `start_pose` on `grid_free_mask` (unknown and occupied cells are
        blocked) to `node_limit` vertices, and return it whole with samples every `spacing_m`
        along each edge (§VI.C evaluates MI at 0.2 m intervals). Same inputs and seed, same tree.
        `occupied_mask`: cells known occupied, never assumed free under the start.
        `attractors` (K, 3) poses: with `PlannerConfig.attractor_bias` > 0 that fraction of the
        samples is drawn about them (OMPL's goal bias over a never-satisfied goal: one pose at
        random per sample, jittered, from a generator seeded with `seed`; `_Attractors`)."""
        free, origin, res = _check_grid(grid_free_mask, origin_xy_m, resolution_m)
        blocked = _check_blocked(occupied_mask, free.shape)
        start = np.asarray(start_pose, dtype=np.float64).reshape(-1)
        if start.shape != (3,) or not np.all(np.isfinite(start)):
            raise ValueError(f"start_pose: expected finite (x, y, yaw), got {start_pose!r}")
        # OMPL skips a start outside SO(2)'s bounds, and yaw = +pi is outside them (-pi is in):
        # wrap the yaw to [-pi, pi) (the root pose is wrapped). A route hop's straight leg
        # heading -x ends at yaw = atan2(0, -1) = +pi; a tree grown from there was the root alone.
        start[2] = math.remainder(start[2], 2.0 * math.pi)  # exact for a yaw in range
        if start[2] >= math.pi:
            start[2] -= 2.0 * math.pi
        bounds = _grid_bounds(free, origin, res)
        if not (bounds[0] <= start[0] < bounds[2] and bounds[1] <= start[1] < bounds[3]):
            raise ValueError(
                f"start_pose: ({start[0]:.3f}, {start[1]:.3f}) is outside the grid "
                f"[{bounds[0]}, {bounds[2]}) x [{bounds[1]}, {bounds[3]})"
            )
        if not (isinstance(seed, int | np.integer) and seed >= 0):
            raise ValueError(f"seed: expected an integer >= 0, got {seed!r}")
        if not (math.isfinite(spacing_m) and spacing_m > 0):
            raise ValueError(f"spacing_m: expected a positive spacing [m], got {spacing_m!r}")
        pulls = np.empty((0, 3))
        if attractors is not None:
            pulls = np.asarray(attractors, dtype=np.float64)
            if pulls.ndim != 2 or pulls.shape[1] != 3 or not np.all(np.isfinite(pulls)):
                raise ValueError(f"attractors: expected finite (K, 3) poses, got {attractors!r}")

        fp = self.footprint
        sweep = self.sweep_allowance_m
        g, g_rrt = _ok_grids(free, origin, res, fp, (0.0, sweep))
        assumed = not bool(_poses_valid(start[None, :], g_rrt, fp)[0])
        if assumed:
            free = _assume_free_under(free, origin, res, start, fp, sweep, blocked)
            g, g_rrt = _ok_grids(free, origin, res, fp, (0.0, sweep))

        t0 = time.perf_counter()
        if _poses_valid(start[None, :], g_rrt, fp)[0]:
            poses, parent, iterations, rounds, calls, capped, stalled = self._rrtstar(
                g_rrt, start, bounds, seed, pulls
            )
        else:  # only at the map's edge, where the outside cannot be assumed free
            poses, parent = start[None, :].copy(), np.full(1, -1, dtype=np.int64)
            iterations, rounds, calls, capped, stalled = 0, 0, 0, False, True
        t1 = time.perf_counter()
        tree, pruned = self._assemble(poses, parent, g, spacing_m)
        t2 = time.perf_counter()
        self.last_stats = GrowStats(
            len(tree.poses),
            iterations,
            rounds,
            calls,
            t1 - t0,
            t2 - t1,
            pruned,
            assumed,
            capped,
            stalled,
        )
        return tree

    def path_to(
        self,
        tree: Tree,
        v: int,
        step_m: float = 0.05,
    ) -> tuple[NDArray[np.float64], NDArray[np.int8]]:
        """Dense poses (K,3) along the Reeds-Shepp curves root -> v, at most `step_m` apart, plus
        every cusp, and gears (K,) int8: the direction of motion from pose k to pose k+1 (+1
        forward, -1 reverse; a cusp pose carries the new gear; the last repeats the one before).
        With step_m = planner.check_resolution_m these are exactly the poses `grow` re-checked."""
        n_v = len(tree.poses)
        if not (isinstance(v, int | np.integer) and 0 <= v < n_v):
            raise ValueError(f"v: expected a vertex index in 0..{n_v - 1}, got {v!r}")
        if not (math.isfinite(step_m) and step_m > 0):
            raise ValueError(f"step_m: expected a positive step [m], got {step_m!r}")
        chain = []
        u = int(v)
        while u > 0:
            chain.append(u)
            u = int(tree.parent[u])
        chain.reverse()
        lengths = [float(tree.cost_m[c] - tree.cost_m[int(tree.parent[c])]) for c in chain]
        return self._dense(tree.poses[[0, *chain]], lengths, step_m)

    def _dense(
        self, waypoints: NDArray[np.float64], lengths: list[float], step_m: float
    ) -> tuple[NDArray[np.float64], NDArray[np.int8]]:
        """`path_to`'s poses and gears along the Reeds-Shepp curves joining `waypoints` (W, 3),
        curve k of length `lengths[k]`."""
        out_p = [waypoints[0][None, :].copy()]
        out_g = [np.ones(1, dtype=np.int8)]
        for a, b, length in zip(waypoints[:-1], waypoints[1:], lengths, strict=True):
            poses, gears = self._curves.edge(a, b, length, step_m)
            out_g[-1][-1] = gears[0]  # the junction pose leaves along this edge
            out_p.append(poses[1:])
            out_g.append(gears[1:])
        return np.concatenate(out_p), np.concatenate(out_g)

    def shortcut_path(
        self,
        tree: Tree,
        v: int,
        free_mask: NDArray[np.bool_],
        origin: NDArray[np.float64],
        res: float,
        *,
        occupied_mask: NDArray[np.bool_] | None = None,
        step_m: float = 0.05,
    ) -> tuple[NDArray[np.float64], NDArray[np.int8]]:
        """The tree path root -> v (`path_to`) shortened by OMPL's rope shortcutting
        (`PathSimplifier.ropeShortcutPath`, Petit & Desbiens 2021, step
        `planner.shortcut_step_m`), on the map the tree was grown on: same end pose, poses and
        gears as `path_to` gives them. The shortcut's motions are checked as RRT*'s are (every
        `check_resolution_m`, disks widened by the sweep allowance, the start's footprint
        exempted as in `grow`), then every pose with the plain rule, as `grow` re-checks its
        edges; the tree path itself where that fails or is not shorter.

        Why: 200 vertices with random headings make winding paths. RRT* rewires each vertex's
        parent but cannot straighten a chain of curves (hall28, frontier, seed 0: the tree paths
        driven were 198.6 m, their shortcuts 166.1 m)."""
        dense, gears = self.path_to(tree, v, step_m)
        if self.cfg.shortcut_step_m <= 0.0 or v == 0 or int(tree.parent[v]) == 0:
            return dense, gears  # one Reeds-Shepp curve is the shortest already
        chain = [int(v)]
        while chain[-1] > 0:
            chain.append(int(tree.parent[chain[-1]]))
        chain.reverse()
        free, origin_a, res_f = _check_grid(free_mask, origin, res)
        blocked = _check_blocked(occupied_mask, free.shape)
        fp = self.footprint
        sweep = self.sweep_allowance_m
        start = tree.poses[0]
        # The validity grids cover the path's window widened by two turning radii (a turn's
        # bulge) and nothing else: a shortcut curve leaving it is refused, never passed.
        window = _window(free, origin_a, res_f, dense, fp, pad_m=2.0 * self.turning_radius_m)
        g, g_rrt = _ok_grids(free, origin_a, res_f, fp, (0.0, sweep), window)
        if not _poses_valid(start[None, :], g_rrt, fp)[0]:
            free = _assume_free_under(free, origin_a, res_f, start, fp, sweep, blocked)
            g, g_rrt = _ok_grids(free, origin_a, res_f, fp, (0.0, sweep), window)
        waypoints = self._rope(tree.poses[chain], g_rrt, _grid_bounds(free, origin_a, res_f))
        lengths = [
            self._curves.distance(a, b) for a, b in zip(waypoints[:-1], waypoints[1:], strict=True)
        ]
        if not sum(lengths) < float(tree.cost_m[v]) - 1e-9:
            return dense, gears
        step = self.cfg.check_resolution_m
        out = self._dense(waypoints, lengths, min(step, step_m))
        if not (_poses_valid(out[0], g, fp).all() and np.allclose(waypoints[-1], tree.poses[v])):
            return dense, gears
        return out if step_m <= step else self._dense(waypoints, lengths, step_m)

    def _rope(
        self,
        chain: NDArray[np.float64],
        g: _OkGrid,
        bounds: tuple[float, float, float, float],
    ) -> NDArray[np.float64]:
        """Waypoints (W, 3) of `chain`'s path after OMPL's rope shortcutting on grid `g`, ends
        kept. Every OMPL object is local, as in `_rrtstar`; rope shortcutting is deterministic
        (it draws no random numbers)."""
        counter = [0]
        si = self._space_information(g, bounds, counter, limit=_ROPE_MAX_CHECKS)
        path = og.PathGeometric(si)
        state = si.allocState()  # Python's to free: si.freeState on it aborts (double free)
        for pose in chain:
            _set(state, pose)
            path.append(state)  # appends a copy
        og.PathSimplifier(si).ropeShortcutPath(path, self.cfg.shortcut_step_m)
        if counter[0] > _ROPE_MAX_CHECKS:
            self.rope_caps += 1
            return chain.copy()  # cut off: the tree path as RRT* made it
        return np.array([_get(path.getState(i)) for i in range(path.getStateCount())])

    def is_valid_path(
        self,
        poses: NDArray[np.float64],
        free_mask: NDArray[np.bool_],
        origin: NDArray[np.float64],
        res: float,
        *,
        assume_start_free: bool = True,
        occupied_mask: NDArray[np.bool_] | None = None,
    ) -> bool:
        """True when every pose's inflated footprint lies on free cells of the current map. The
        first pose is where the robot stood when the path was planned; with assume_start_free
        its footprint counts as free, as in `grow` (the lidar may never see under the car),
        except cells of `occupied_mask`."""
        free, origin_a, res_f = _check_grid(free_mask, origin, res)
        blocked = _check_blocked(occupied_mask, free.shape)
        p = _check_poses(poses, "poses")
        if len(p) == 0:
            return True
        fp = self.footprint
        if not assume_start_free:
            return _all_valid(p, free, origin_a, res_f, fp)
        window = _window(free, origin_a, res_f, p, fp)
        g = self._exempt_grid(free, origin_a, res_f, p[0], window, blocked)
        return bool(_poses_valid(p, g, fp).all())

    def body_clear(
        self,
        poses: NDArray[np.float64],
        occupied_mask: NDArray[np.bool_],
        origin: NDArray[np.float64],
        res: float,
    ) -> bool:
        """True when the bare body (no `margin_m`) at every pose passes the validity rule's
        test against the cells of `occupied_mask` alone (unknown cells count as free): a body
        that fails it may be touching a known obstacle (the test is conservative by its slack,
        1.5 sub-cell diagonals, and its covering disks' overhang)."""
        occ, origin_a, res_f = check_mask_args(
            occupied_mask, origin, res, "occupied_mask", "grid.occupied_mask()"
        )
        p = _check_poses(poses, "poses")
        if len(p) == 0:
            return True
        return _all_valid(p, ~occ, origin_a, res_f, self._body)

    def _exempt_grid(
        self,
        free: NDArray[np.bool_],
        origin: NDArray[np.float64],
        res: float,
        start: NDArray[np.float64],
        window: tuple[slice, slice],
        blocked: NDArray[np.bool_] | None,
    ) -> _OkGrid:
        """The validity grid on `window`, with `start`'s footprint counted as free (cells of
        `blocked` excepted) when the pose is not valid as the map stands: the same exemption
        as `grow`'s, for paths that start where the robot stands."""
        fp = self.footprint
        g = _ok_grid(free, origin, res, fp, window)
        if _poses_valid(start[None, :], g, fp)[0]:
            return g
        assumed = _assume_free_under(free, origin, res, start, fp, self.sweep_allowance_m, blocked)
        return _ok_grid(assumed, origin, res, fp, window)

    def poses_valid(
        self,
        poses: NDArray[np.float64],
        free_mask: NDArray[np.bool_],
        origin: NDArray[np.float64],
        res: float,
    ) -> NDArray[np.bool_]:
        """(K,) bool per pose, the planner's validity rule on `free_mask` (no start exemption)."""
        free, origin_a, res_f = _check_grid(free_mask, origin, res)
        p = _check_poses(poses, "poses")
        fp = self.footprint
        return _poses_valid(p, _ok_grid(free, origin_a, res_f, fp), fp)

    def turn(
        self,
        free_mask: NDArray[np.bool_],
        origin: NDArray[np.float64],
        res: float,
        start_pose: Pose2,
        target_yaw: float,
        *,
        occupied_mask: NDArray[np.bool_] | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.int8]] | None:
        """A multi-point turn (`plan.turn.k_turn`) from `start_pose` to a heading within
        `plan.turn.YAW_TOL_RAD` of `target_yaw` [rad]: (poses, gears) as `path_to` gives them,
        every pose valid by `is_valid_path`'s rule (the start's footprint exempted the same
        way), or None where no turn of `plan.turn.MAX_LEGS` legs fits (or none is needed)."""
        free, origin_a, res_f = _check_grid(free_mask, origin, res)
        blocked = _check_blocked(occupied_mask, free.shape)
        start = _check_poses(np.asarray(start_pose, np.float64).reshape(1, -1), "start_pose")[0]
        if not math.isfinite(target_yaw):
            raise ValueError(f"target_yaw: expected a finite heading [rad], got {target_yaw!r}")
        fp = self.footprint
        window = _window(
            free, origin_a, res_f, turn_window_poses(start, self.turning_radius_m, fp), fp
        )
        g = self._exempt_grid(free, origin_a, res_f, start, window, blocked)
        return k_turn(
            start,
            float(target_yaw),
            self.turning_radius_m,
            self.cfg.check_resolution_m,
            lambda p: _poses_valid(p, g, fp),
        )

    def _moves_m(self, step_m: float, reach_m: float) -> float:
        """[m] the most a body point `reach_m` from the rear axle lies from the nearest of poses
        checked every `step_m` along a curve of the planning turning radius."""
        return 0.5 * step_m * math.hypot(1.0, reach_m / self.turning_radius_m)

    def escape(
        self,
        free_mask: NDArray[np.bool_],
        origin: NDArray[np.float64],
        res: float,
        start_pose: Pose2,
        *,
        occupied_mask: NDArray[np.bool_],
    ) -> tuple[NDArray[np.float64], NDArray[np.int8]] | None:
        """A way out for a car the validity rule rejects where it stands (a known obstacle
        within `margin_m` of its body, so `grow` returns the root alone and no hop or turn
        leaves it): the shortest Reeds-Shepp curve, within `_ESCAPE_REACH_M`, to a pose the rule
        accepts on `free_mask` with no start exemption (with `goal_tolerance_m` and the sweep
        allowance to spare, so that a tree grows where the car stops), along which the bare
        body box keeps `_ESCAPE_CLEAR_M` from every cell that is not free, or, nearer than that
        where it stands, never comes nearer (`footprint.box_clearance` at poses every
        `_ESCAPE_CHECK_M`; between two of them a corner moves less than that clearance, so
        the continuous motion stays clear). Unknown
        cells under the body count as free (the car stands there); None where a known
        obstacle's cell overlaps it, or where no curve passes. (poses, gears) as `rs_path`
        gives them. OMPL has no planner for "reach any valid state" (a goal region sampled by
        RRT would draw from the same few valid poses), so the targets are a lattice, nearest
        by Reeds-Shepp length first."""
        free, origin_a, res_f = _check_grid(free_mask, origin, res)
        occ = _check_blocked(occupied_mask, free.shape)
        start = _check_poses(np.asarray(start_pose, np.float64).reshape(1, -1), "start_pose")[0]
        box = self._body.box_m
        if box is None or occ is None:  # the ground robot turns in place: no escape needed
            return None
        reach = _ESCAPE_REACH_M
        step = _ESCAPE_STEP_M
        k = int(round(reach / step))
        dx, dy = np.meshgrid(np.arange(-k, k + 1) * step, np.arange(-k, k + 1) * step)
        near = np.hypot(dx, dy).ravel() <= reach
        xs, ys = start[0] + dx.ravel()[near], start[1] + dy.ravel()[near]
        yaws = start[2] + _ESCAPE_YAWS_RAD
        targets = np.column_stack(
            [np.repeat(xs, len(yaws)), np.repeat(ys, len(yaws)), np.tile(yaws, len(xs))]
        )
        fp = self.footprint
        # Where the follower stops (within goal_tolerance_m of the end), a tree must grow:
        # RRT*'s start needs the sweep allowance too (`grow`).
        extra = self.robot.goal_tolerance_m + self.sweep_allowance_m
        window = _window(free, origin_a, res_f, targets, fp, extra)
        ok = _poses_valid(targets, _ok_grids(free, origin_a, res_f, fp, (extra,), window)[0], fp)
        targets = targets[ok]
        if len(targets) == 0:
            return None
        # The cells that are not free within any curve's reach (outside the grid included).
        corner = math.hypot(max(abs(box[0]), abs(box[1])), box[2])  # [m] from the rear axle
        span = _ESCAPE_DETOUR * reach + corner + _ESCAPE_CLEAR_M + 2.0 * res_f
        n = int(math.ceil(span / res_f))
        cx, cy = (int(math.floor((start[i] - origin_a[i]) / res_f)) for i in (0, 1))
        jy, jx = np.mgrid[cy - n : cy + n + 1, cx - n : cx + n + 1]
        inside = (jy >= 0) & (jy < free.shape[0]) & (jx >= 0) & (jx < free.shape[1])
        jyc, jxc = np.clip(jy, 0, free.shape[0] - 1), np.clip(jx, 0, free.shape[1] - 1)
        blocked = ~inside | ~free[jyc, jxc]
        known = inside & occ[jyc, jxc]
        xy = origin_a + (np.column_stack([jx[blocked], jy[blocked]]) + 0.5) * res_f
        known = known[blocked]
        h = 0.5 * res_f
        gaps0 = _box_gaps(start[None, :], box, xy, h)[0]
        if np.any(known & (gaps0 <= 0.0)):
            return None
        xy = xy[gaps0 > 0.0]  # unknown cells under the body: free, the car stands there
        clear0 = gaps0[gaps0 > 0.0]  # `box_clearance` at the start, from the gaps at hand
        need = min(_ESCAPE_CLEAR_M, float(clear0.min()) if clear0.size else math.inf)
        if need <= self._moves_m(_ESCAPE_CHECK_M, corner):
            return None
        dist = np.array([self._curves.distance(start, t) for t in targets])
        for i in np.argsort(dist, kind="stable")[:_ESCAPE_TRIES]:
            if dist[i] > _ESCAPE_DETOUR * reach:
                break
            poses, gears = self._curves.edge(start, targets[i], dist[i], _ESCAPE_CHECK_M)
            lo = poses[:, :2].min(axis=0) - (corner + need + h)
            hi = poses[:, :2].max(axis=0) + (corner + need + h)
            sel = np.all((xy >= lo) & (xy <= hi), axis=1)
            if np.all(box_clearance(poses[1:], box, xy[sel], h) >= need):
                return poses, gears
        return None

    def rs_distance(self, a: Pose2, b: Pose2) -> float:
        """[m] Reeds-Shepp path length from pose a to pose b."""
        return self._curves.distance(np.asarray(a, np.float64), np.asarray(b, np.float64))

    def rs_path(
        self,
        a: Pose2,
        b: Pose2,
        step_m: float = 0.05,
    ) -> tuple[NDArray[np.float64], NDArray[np.int8]]:
        """Poses and gears along the shortest Reeds-Shepp curve a -> b (as in `path_to`)."""
        a_ = np.asarray(a, np.float64)
        b_ = np.asarray(b, np.float64)
        return self._curves.edge(a_, b_, self._curves.distance(a_, b_), step_m)

    # -- internals ----------------------------------------------------------------------------

    def _space_information(
        self,
        g: _OkGrid,
        bounds: tuple[float, float, float, float],
        counter: list[int],
        limit: int | None = None,
    ) -> object:
        """A set-up SpaceInformation: the Reeds-Shepp space on `bounds`, the validity callback
        on `g` (calls counted in `counter`, every state invalid past `limit`), motions checked
        every `check_resolution_m`."""
        si = ob.SpaceInformation(_rs_space(self.turning_radius_m, bounds))
        si.setStateValidityChecker(_make_checker(g, self.footprint, counter, limit))
        # A fraction of the space's maximum extent: RS motions are checked every check_resolution_m
        # of arc length (validSegmentCount = ceil(RS distance / longest valid segment)).
        si.setStateValidityCheckingResolution(self.cfg.check_resolution_m / si.getMaximumExtent())
        si.setup()
        return si

    def _rrtstar(
        self,
        g: _OkGrid,
        start: NDArray[np.float64],
        bounds: tuple[float, float, float, float],
        seed: int,
        pulls: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64], NDArray[np.int64], int, int, int, bool, bool]:
        """Run RRT* to the node limit on `g` (the grid with the sweep allowance); vertex poses and
        final parents in BFS order from the root. Every OMPL object is created here, after
        reseeding, and dies on return."""
        cfg = self.cfg
        level = ou.getLogLevel()
        ou.setLogLevel(ou.LOG_NONE)  # silences "Random number generation already started"
        ou.RNG.setSeed(int(seed) % _OMPL_SEED_MOD + 1)
        ou.setLogLevel(level)

        counter = [0]
        si = self._space_information(g, bounds, counter)
        root = si.allocState()
        _set(root, start)
        pdef = ob.ProblemDefinition(si)
        pdef.addStartState(root)
        # Exploration has no goal; RRT* needs one. A goal state with threshold 0 is never
        # satisfied (distance < 0 is impossible) and, with goal bias 0, never sampled.
        bias = cfg.attractor_bias if len(pulls) else 0.0
        if bias > 0.0:
            goal = _Attractors(si, pulls, seed)
        else:
            goal = ob.GoalState(si)
            goal.setState(root)
        goal.setThreshold(0.0)
        pdef.setGoal(goal)
        planner = og.RRTstar(si)
        planner.setRange(cfg.range_m)
        planner.setGoalBias(bias)
        planner.setProblemDefinition(pdef)
        planner.setup()

        # Each RRT* iteration adds at most one vertex, so solving for (limit - count) iterations
        # cannot overshoot; repeat until the count is reached, time runs out, or a boxed-in start
        # has added nothing for _STALL_ITERATIONS iterations.
        deadline = time.perf_counter() + cfg.max_time_s
        n_vertices = 1
        rounds = 0
        idle = 0
        capped = stalled = False
        data = None
        while n_vertices < cfg.node_limit:
            done_iterations = int(planner.numIterations())
            if done_iterations >= cfg.max_iterations:
                break
            if time.perf_counter() >= deadline:
                capped = True
                break
            if idle >= _STALL_ITERATIONS:
                stalled = True
                break
            budget = min(cfg.node_limit - n_vertices, cfg.max_iterations - done_iterations)
            count = [0]

            def stop(count: list[int] = count, budget: int = budget) -> bool:
                count[0] += 1
                return count[0] > budget or time.perf_counter() >= deadline

            planner.solve(ob.PlannerTerminationCondition(stop))
            rounds += 1
            data = ob.PlannerData(si)  # fresh each time: a reused one keeps stale vertices
            planner.getPlannerData(data)
            before, n_vertices = n_vertices, int(data.numVertices())
            idle = idle + budget if n_vertices == before else 0
        if data is None:
            data = ob.PlannerData(si)
            planner.getPlannerData(data)
        poses, parent = _extract(data, start)
        iterations = int(planner.numIterations())
        return poses, parent, iterations, rounds, counter[0], capped, stalled

    def _assemble(
        self, poses: NDArray[np.float64], parent: NDArray[np.int64], g: _OkGrid, spacing_m: float
    ) -> tuple[Tree, int]:
        """Costs as Reeds-Shepp lengths along the final parents, the dense re-check of every edge
        (poses every check_resolution_m, cusps and samples: RRT* checked its motions at the same
        step, so this is a guard against a sample or cusp between checked poses), samples."""
        n = len(poses)
        curves = self._curves
        step = self.cfg.check_resolution_m
        cost = np.zeros(n)
        cusps = np.zeros(n, dtype=np.int64)
        last_gear = np.zeros(n, dtype=np.int8)  # the gear each vertex is reached in
        edge_samples: list[NDArray[np.float64]] = [poses[:1].copy()]
        checked: list[NDArray[np.float64]] = [poses[:1]]
        for v in range(1, n):
            p = int(parent[v])
            length = curves.distance(poses[p], poses[v])
            cost[v] = cost[p] + length
            dense, gears = curves.edge(poses[p], poses[v], length, step)
            # gears[-1] repeats the last motion's gear; a joint with the parent's edge in
            # the other gear is a stop too
            turns = int(np.count_nonzero(gears[1:-1] != gears[:-2]))
            joint = int(p > 0 and gears[0] != last_gear[p])
            cusps[v] = cusps[p] + turns + joint
            last_gear[v] = gears[-1]
            k0 = int(math.floor(cost[p] / spacing_m)) + 1
            k1 = int(math.floor(cost[v] / spacing_m))
            smp = np.empty((max(0, k1 - k0 + 1), 3))
            for i, k in enumerate(range(k0, k1 + 1)):
                t = min(1.0, max(0.0, (k * spacing_m - cost[p]) / max(length, 1e-12)))
                smp[i] = curves._at(t)  # curves.edge left this edge's ends in curves.a / .b
            edge_samples.append(smp)
            checked.append(np.concatenate([dense, smp]))
        owner = np.repeat(np.arange(n), [len(c) for c in checked])
        bad = ~_poses_valid(np.concatenate(checked), g, self.footprint)
        keep = np.bincount(owner[bad], minlength=n) == 0
        # The root is where the robot is: it stays even when a known obstacle within the margin
        # makes it invalid (its edges, which start there, are then dropped).
        keep[0] = True
        for v in range(1, n):  # BFS order: a parent's verdict is final before its children's
            keep[v] &= keep[parent[v]]
        pruned = int(n - keep.sum())
        new_index = np.cumsum(keep) - 1  # BFS order survives dropping whole subtrees
        kept = np.flatnonzero(keep)
        poses_k = poses[kept]
        parent_k = np.where(parent[kept] >= 0, new_index[np.maximum(parent[kept], 0)], -1)
        cost_k = cost[kept]
        cusps_k = cusps[kept]
        smp_k = [edge_samples[i] for i in kept]
        counts = np.array([len(s) for s in smp_k], dtype=np.int64)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        samples = np.concatenate(smp_k) if len(smp_k) else np.empty((0, 3))
        sample_vertex = np.repeat(np.arange(len(kept), dtype=np.int64), counts)
        child_start, child_index = children_csr(parent_k)
        arrays = (
            poses_k,
            parent_k.astype(np.int64),
            cost_k,
            samples,
            sample_vertex,
            starts,
            counts,
            child_start,
            child_index,
            cusps_k,
        )
        for a in arrays:
            a.setflags(write=False)
        return Tree(*arrays), pruned


# `PlannerConfig.attractor_bias`: the spread of a goal sample about its attractor pose. OMPL's
# GoalStates hands out the same states again and again; the same sample steered from the same
# nearest vertex makes the same new state, and RRT* keeps such duplicates (59 distinct poses
# among a test tree's 80 vertices). Neighbour queries then tie on distance, and the ties did not
# fall the same way each time: the same seed grew a different tree in 7 of 12 repeats. With the
# jitter, 80 of 80 were distinct and 12 of 12 repeats the same.
_ATTRACT_XY_SD_M = 0.1  # [m] about half the 0.25 m viewpoint lattice
_ATTRACT_YAW_SD_RAD = 0.2  # [rad]


class _Attractors(ob.GoalSampleableRegion):
    """RRT*'s never-satisfied goal (threshold 0) whose samples are the attractor poses, one
    drawn at random per sample and jittered by `_ATTRACT_XY_SD_M`, `_ATTRACT_YAW_SD_RAD`, from
    a generator seeded with the growth's seed (so the same seed gives the same tree)."""

    def __init__(self, si: object, poses: NDArray[np.float64], seed: int):
        super().__init__(si)
        self.setThreshold(0.0)
        self._poses = poses
        self._rng = np.random.default_rng(seed)

    def distanceGoal(self, state: object) -> float:  # noqa: N802 (OMPL's name)
        return 1.0

    def sampleGoal(self, state: object) -> None:  # noqa: N802 (OMPL's name)
        x, y, yaw = self._poses[int(self._rng.integers(len(self._poses)))]
        dx, dy, dyaw = self._rng.normal(size=3)
        state.setXY(x + _ATTRACT_XY_SD_M * dx, y + _ATTRACT_XY_SD_M * dy)  # type: ignore[attr-defined]
        state.setYaw(math.remainder(yaw + _ATTRACT_YAW_SD_RAD * dyaw, 2.0 * math.pi))  # type: ignore[attr-defined]

    def maxSampleCount(self) -> int:  # noqa: N802 (OMPL's name)
        return 1 << 30


def _extract(
    data: object,
    start: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Vertex poses and final parents (RRT* rewires; PlannerData's edges are the final ones),
    renumbered breadth-first from the root (`tree.bfs_renumber`)."""
    n = int(data.numVertices())  # type: ignore[attr-defined]
    if n == 0:  # node_limit 1: RRT* adds its start only when it solves
        return start[None, :].copy(), np.full(1, -1, dtype=np.int64)
    raw = np.empty((n, 3))
    kids: list[list[int]] = []
    for i in range(n):
        raw[i] = _get(data.getVertex(i).getState())  # type: ignore[attr-defined]
        kids.append([int(j) for j in data.getEdges(i)])  # type: ignore[attr-defined]
    return bfs_renumber(raw, kids, start)
