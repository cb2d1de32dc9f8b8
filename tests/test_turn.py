"""carexplore.plan.turn (multi-point turns) against truth: the arc closed form against the
simulator's integrated bicycle model, feasibility checked by the brute-force box rasterisation
and the planner's own path check, and places too tight to turn in."""

from __future__ import annotations

import math

import numpy as np
import pytest

from carexplore.plan.rrt import Planner
from carexplore.plan.turn import YAW_TOL_RAD, arc
from carexplore.sim.vehicle import PathFollower, bicycle_step
from tests.test_planner import RES, box_cells_free, scenario
from tests.test_vehicle import _cross_track

SIZE_M = 8.0


def corridor(width_m: float) -> np.ndarray:
    """Free cells of an east-west corridor `width_m` wide through the middle of the map."""
    n = int(round(SIZE_M / RES))
    y = (np.arange(n) + 0.5) * RES
    free = np.zeros((n, n), dtype=bool)
    free[np.abs(y - SIZE_M / 2) < width_m / 2, 5:-5] = True
    return free


def _yaw_err(a: float, b: float) -> float:
    return abs(math.remainder(a - b, 2 * math.pi))


@pytest.mark.parametrize("gear", [1, -1])
@pytest.mark.parametrize("curvature", [1.0, -0.8, 0.0])
def test_arc_is_the_bicycle_model_at_constant_steering(gear: int, curvature: float) -> None:
    wheelbase = 0.325
    steer = math.atan(curvature * wheelbase)
    pose = np.array([1.0, 2.0, 0.7])
    dt, speed = 1e-4, 0.5 * gear
    p = pose.copy()
    for _ in range(int(round(1.2 / 0.5 / dt))):  # 1.2 m of arc
        p = np.asarray(bicycle_step(p, steer, speed, wheelbase, dt))
    closed = arc(pose, gear, curvature, np.array([1.2]))[0]
    assert np.allclose(closed[:2], p[:2], atol=1e-3)
    assert _yaw_err(closed[2], p[2]) < 1e-3


def _check_turn(planner: Planner, free: np.ndarray, start: np.ndarray, target: float, out):
    """Every pose valid (brute force and the planner's own path check), within one check step
    of the next, along arcs no tighter than the planner's radius, ending at the heading."""
    poses, gears = out
    assert len(poses) == len(gears)
    assert np.allclose(poses[0, :2], start[:2]) and _yaw_err(poses[0, 2], start[2]) < 1e-12
    assert _yaw_err(poses[-1, 2], target) <= YAW_TOL_RAD + 1e-9
    step = planner.cfg.check_resolution_m
    d = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    assert d.max() <= step + 1e-9
    dyaw = np.abs(np.remainder(np.diff(poses[:, 2]) + math.pi, 2 * math.pi) - math.pi)
    # the radius of the circle through two poses a chord d apart with headings dyaw apart
    turning = dyaw > 1e-12
    radius = d[turning] / (2.0 * np.sin(0.5 * dyaw[turning]))
    assert np.all(radius >= planner.turning_radius_m * (1 - 1e-6))
    # the motion between two poses is in the gear the first one carries
    h = np.column_stack([np.cos(poses[:-1, 2]), np.sin(poses[:-1, 2])])
    along = np.sum(np.diff(poses[:, :2], axis=0) * h, axis=1)
    assert np.all(np.sign(along) == gears[:-1])
    robot = planner.robot
    margin = planner.cfg.margin_m
    assert all(box_cells_free(free, p, robot, margin) for p in poses)
    assert planner.is_valid_path(poses, free, np.zeros(2), RES, assume_start_free=False)


def test_open_space_turns_round_in_one_arc() -> None:
    planner = Planner(scenario(size_m=SIZE_M))
    free = np.ones((160, 160), dtype=bool)
    start = np.array([4.0, 4.0, math.pi])
    out = planner.turn(free, np.zeros(2), RES, start, 0.0)
    assert out is not None
    _check_turn(planner, free, start, 0.0, out)
    poses, gears = out
    assert np.all(gears == gears[0])  # no cusp
    # one half circle: pi r of arc, turned exactly round
    length = np.hypot(*np.diff(poses[:, :2], axis=0).T).sum()
    assert length == pytest.approx(math.pi * planner.turning_radius_m, rel=1e-3)
    assert _yaw_err(poses[-1, 2], 0.0) < 1e-9


def test_a_corridor_narrower_than_a_u_turn_gets_a_k_turn() -> None:
    """1.4 m: the two-rooms test's corridor. A U-turn at 1.06 m radius needs > 2.5 m."""
    planner = Planner(scenario(size_m=SIZE_M))
    free = corridor(1.4)
    start = np.array([4.0, 4.0, math.pi])
    assert not planner.is_valid_path(
        planner.rs_path(start, np.array([4.0, 4.0, 0.0]), 0.05)[0], free, np.zeros(2), RES
    )  # the Reeds-Shepp curve to the turned pose sweeps the walls
    out = planner.turn(free, np.zeros(2), RES, start, 0.0)
    assert out is not None
    _check_turn(planner, free, start, 0.0, out)
    cusps = int(np.count_nonzero(np.diff(out[1][:-1].astype(int))))
    assert cusps == 4  # a five-point turn


@pytest.mark.parametrize("target", [0.5 * math.pi, -0.5 * math.pi])
def test_a_quarter_turn_in_a_corridor_is_one_cusp(target: float) -> None:
    """Facing a side wall is a forward arc, a cusp and a reverse arc (or the other way)."""
    planner = Planner(scenario(size_m=SIZE_M))
    free = corridor(1.6)
    start = np.array([4.0, 4.0, math.pi])
    out = planner.turn(free, np.zeros(2), RES, start, target)
    assert out is not None
    _check_turn(planner, free, start, target, out)
    assert int(np.count_nonzero(np.diff(out[1][:-1].astype(int)))) == 1


@pytest.mark.parametrize(("width_m", "cusps"), [(1.3, 5), (1.2, 8), (1.1, 12)])
def test_narrower_corridors_take_more_cusps(width_m: float, cusps: int) -> None:
    planner = Planner(scenario(size_m=SIZE_M))
    free = corridor(width_m)
    start = np.array([4.0, 4.0, math.pi])
    out = planner.turn(free, np.zeros(2), RES, start, 0.0)
    assert out is not None
    _check_turn(planner, free, start, 0.0, out)
    assert int(np.count_nonzero(np.diff(out[1][:-1].astype(int)))) == cusps


def test_too_tight_to_turn_gives_none() -> None:
    """A 0.7 m corridor: the inflated car (0.4 m wide, 0.65 m long) cannot turn round."""
    planner = Planner(scenario(size_m=SIZE_M))
    free = corridor(0.7)
    start = np.array([4.0, 4.0, math.pi])
    assert planner.is_valid_path(start[None, :], free, np.zeros(2), RES, assume_start_free=False)
    assert planner.turn(free, np.zeros(2), RES, start, 0.0) is None


def test_no_turn_when_already_facing_the_heading() -> None:
    planner = Planner(scenario(size_m=SIZE_M))
    free = corridor(1.4)
    start = np.array([4.0, 4.0, 0.1])
    assert planner.turn(free, np.zeros(2), RES, start, 0.0) is None


def test_the_short_way_round_is_taken() -> None:
    """+100 deg in the open: one left arc of 100 deg, not 260 deg to the right."""
    planner = Planner(scenario(size_m=SIZE_M))
    free = np.ones((160, 160), dtype=bool)
    start = np.array([4.0, 4.0, 0.3])
    target = 0.3 + math.radians(100.0)
    out = planner.turn(free, np.zeros(2), RES, start, target)
    assert out is not None
    _check_turn(planner, free, start, target, out)
    yaw = np.unwrap(out[0][:, 2])
    assert np.all(np.diff(yaw) > 0)
    assert yaw[-1] - yaw[0] == pytest.approx(math.radians(100.0))


def test_bad_input_raises() -> None:
    planner = Planner(scenario(size_m=SIZE_M))
    free = corridor(1.4)
    with pytest.raises(ValueError, match="start_pose"):
        planner.turn(free, np.zeros(2), RES, np.array([4.0, math.nan, 0.0]), 0.0)
    with pytest.raises(ValueError, match="target_yaw"):
        planner.turn(free, np.zeros(2), RES, np.array([4.0, 4.0, 0.0]), math.inf)


@pytest.mark.parametrize("width_m", [1.1, 1.2, 1.3])
def test_a_k_turn_driven_by_the_follower_stays_on_its_checked_path(width_m: float) -> None:
    """The car that drives a many-cusp turn (the follower, closed loop on the exact bicycle
    model) sweeps the path that was checked: within 1 cm of it at every control step, its bare
    box in free cells, ending turned round. Each leg starts where the last one ended only if
    the follower reaches each cusp (`cusp_tolerance_m`, what the explorer hands it for a
    turn): at the 5 cm goal tolerance the car ended 0.40 m off its path in the 1.1 m strip."""
    planner = Planner(scenario(size_m=SIZE_M))
    free = corridor(width_m)
    start = np.array([4.0, 4.0, math.pi])
    out = planner.turn(free, np.zeros(2), RES, start, 0.0)
    assert out is not None
    poses, gears = out
    robot = planner.robot
    follower = PathFollower(robot)
    follower.set_path(poses, gears, cusp_tolerance_m=robot.cusp_tolerance_m)
    p, traj = start.copy(), [start.copy()]
    for _ in range(5000):
        steer, speed = follower.control(p)
        if follower.done:
            break
        p = np.asarray(bicycle_step(p, steer, speed, robot.wheelbase_m, robot.control_dt_s))
        traj.append(p)
    assert follower.done
    traj_a = np.array(traj)
    assert _cross_track(traj_a[:, :2], poses[:, :2]) < 0.01
    assert all(box_cells_free(free, q, robot, 0.0) for q in traj_a)
    assert _yaw_err(traj_a[-1, 2], 0.0) <= YAW_TOL_RAD + 0.05
