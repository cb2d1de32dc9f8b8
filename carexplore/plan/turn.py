"""Turning the car round where a Reeds-Shepp curve cannot: a multi-point turn (K-turn) of
full-lock arcs in alternating gears, each as long as the planner's validity rule allows.

Why hand-written: OMPL's Reeds-Shepp shortest paths ignore obstacles and have at most two cusps,
so in a corridor narrower than a U-turn circle the curve to the reversed pose sweeps the walls;
RRT* finds a many-cusp turn only with many samples in a small space. A K-turn is the textbook
manoeuvre for it: a forward arc steered one way, a reverse arc steered the other (both rotate
the car the same way), repeated until the heading is reached. Each leg is a Reeds-Shepp arc
(turning radius `Planner.turning_radius_m`), checked every `check_resolution_m` like a tree
edge, so the path is as feasible as any other the car follows.

Pure functions on arrays; the planner's validity grid is built once per call on a window round
the start (poses outside it count as invalid, so the window only makes the rule stricter).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from carexplore.plan.footprint import Footprint

Validity = Callable[[NDArray[np.float64]], NDArray[np.bool_]]  # poses (K,3) -> (K,) valid

# legs (arcs) a turn may use at most. The inflated 0.55 m car at 1.06 m turning radius turns
# round in 5 legs in a 1.4 m wide free strip, 6 in 1.3 m, 9 in 1.2 m (the two-rooms test's
# corridor as the map knows it), 13 in 1.1 m; in 0.7 m it cannot (tests/test_turn.py).
MAX_LEGS = 15
# [rad] a turn is done when the heading is within this of the target
YAW_TOL_RAD = math.radians(15.0)


def arc(
    pose: NDArray[np.float64], gear: int, curvature: float, s_m: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Poses (K,3) along the circular arc from `pose` at arc lengths `s_m` (K,) >= 0, driven in
    `gear` (+1 forward, -1 reverse) with signed `curvature` [1/m] (>0 steers left): the rear axle
    of the kinematic bicycle at constant steering (dyaw = gear * curvature * ds)."""
    x, y, th = (float(v) for v in pose)
    yaw = th + gear * curvature * s_m
    if abs(curvature) < 1e-12:
        return np.column_stack(
            [x + gear * s_m * math.cos(th), y + gear * s_m * math.sin(th), yaw]
        )
    return np.column_stack(
        [
            x + (np.sin(yaw) - math.sin(th)) / curvature,
            y - (np.cos(yaw) - math.cos(th)) / curvature,
            yaw,
        ]
    )


def k_turn(
    start: NDArray[np.float64],
    target_yaw: float,
    radius_m: float,
    step_m: float,
    valid: Validity,
    *,
    max_legs: int = MAX_LEGS,
    tol_rad: float = YAW_TOL_RAD,
) -> tuple[NDArray[np.float64], NDArray[np.int8]] | None:
    """The K-turn with the fewest legs (then the shortest) from `start` to a heading within
    `tol_rad` of `target_yaw`: both senses of rotation, either gear first; each leg a
    full-lock arc (radius `radius_m`) as long as `valid` ((K,3) poses -> (K,) bool) holds, up
    to the heading still to turn. Returns poses (K,3), every <= `step_m` of arc, with every
    cusp, and gears (K,) as `Planner.path_to` gives them (the gear from pose k to k+1, a cusp
    pose carrying the new gear); None when no turn within `max_legs` legs reaches the heading
    (a place too tight to turn in) or the car faces it already."""
    err = math.remainder(target_yaw - float(start[2]), 2.0 * math.pi)
    if abs(err) <= tol_rad:
        return None
    best: tuple[tuple[int, float], list[NDArray[np.float64]], list[int]] | None = None
    for sense in (1 if err > 0 else -1, -1 if err > 0 else 1):
        # yaw still to turn in this sense [rad], > 0
        need0 = err * sense if err * sense > 0 else err * sense + 2.0 * math.pi
        for first in (1, -1):
            legs, gears, total = _turn(
                start, sense, need0, first, radius_m, step_m, valid, max_legs, tol_rad
            )
            # Every leg is a full-lock arc, so a turn's length is r x the angle it turns: the
            # sense decides it, and the cusps (a stop each) decide between the two gears.
            key = (len(legs), total) if legs is not None else None
            if key is not None and (best is None or key < best[0]):
                best = (key, legs, gears)
    if best is None:
        return None
    _, legs, gears = best
    poses = [start[None, :].astype(np.float64)]
    out_g: list[NDArray[np.int8]] = []
    for leg, g in zip(legs, gears, strict=True):
        poses.append(leg)
        out_g.append(np.full(len(leg), g, dtype=np.int8))
    p = np.concatenate(poses)
    p[:, 2] = np.remainder(p[:, 2] + math.pi, 2.0 * math.pi) - math.pi
    # gear k: from pose k to k+1; the start leaves in the first gear, the last pose repeats.
    g_all = np.concatenate([np.array([gears[0]], np.int8), *out_g])
    g_all[:-1] = g_all[1:].copy()
    return p, g_all


def _turn(
    start: NDArray[np.float64],
    sense: int,
    need: float,
    gear: int,
    radius_m: float,
    step_m: float,
    valid: Validity,
    max_legs: int,
    tol_rad: float,
) -> tuple[list[NDArray[np.float64]] | None, list[int] | None, float]:
    """One K-turn: legs alternate gears from `gear`, each rotating by `sense`; (legs, gears,
    length) or (None, None, inf)."""
    pose = np.asarray(start, np.float64)
    legs: list[NDArray[np.float64]] = []
    gears: list[int] = []
    total = 0.0
    for _ in range(max_legs):
        # forward steers into the sense of rotation, reverse against it
        curvature = gear * sense / radius_m
        s_max = need * radius_m
        n = max(1, int(math.ceil(s_max / step_m)))
        s = np.linspace(0.0, s_max, n + 1)[1:]
        poses = arc(pose, gear, curvature, s)
        ok = valid(poses)
        k = int(np.argmin(ok)) if not ok.all() else len(ok)  # the valid prefix
        if k == 0:
            return None, None, math.inf
        legs.append(poses[:k])
        gears.append(gear)
        total += float(s[k - 1])
        need -= float(s[k - 1]) / radius_m
        pose = poses[k - 1]
        if need <= tol_rad:
            return legs, gears, total
        if k < 2:  # a leg of one step does not open a way round: boxed in
            return None, None, math.inf
        gear = -gear
    return None, None, math.inf


def turn_window_poses(start: NDArray[np.float64], radius_m: float, fp: Footprint) -> NDArray:
    """Four poses at the corners of the square that holds every rear-axle position of a turn
    from `start` (a leg turning by a moves the axle a chord 2 r sin(a/2) <= r a, and a turn
    rotates by less than 2 pi in all; the disks reach `fp`'s largest offset further): what
    `plan.rrt._window` sizes the validity grid from."""
    h = 2.0 * math.pi * radius_m + max(abs(o) for o in fp.offsets_m)
    x, y = float(start[0]), float(start[1])
    return np.array([[x - h, y - h, 0.0], [x + h, y - h, 0.0], [x - h, y + h, 0.0],
                     [x + h, y + h, 0.0]])
