"""Vehicle models against closed forms and numerical integration; path followers on feasible
paths (straight, a min-radius arc, a cusp) end at the goal with bounded cross-track error."""

from __future__ import annotations

import math

import numpy as np
import pytest

from carexplore.config import RobotConfig
from carexplore.sim.vehicle import (
    DiskFollower,
    PathFollower,
    bicycle_step,
    make_follower,
    unicycle_step,
    wrap_angle,
)

CAR = RobotConfig()


def _rk4(pose, f, t_s, n=4000):
    """Reference: classical RK4 on the ODE pose' = f(pose)."""
    p = np.array(pose, dtype=np.float64)
    h = t_s / n
    for _ in range(n):
        k1 = f(p)
        k2 = f(p + 0.5 * h * k1)
        k3 = f(p + 0.5 * h * k2)
        k4 = f(p + h * k3)
        p = p + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return p


@pytest.mark.parametrize("steer", [0.34, -0.2, 0.05])
@pytest.mark.parametrize("speed", [0.8, -0.6])
def test_constant_steer_drives_the_circle_of_radius_wheelbase_over_tan_steer(steer, speed):
    L = CAR.wheelbase_m
    R = L / math.tan(steer)  # signed: > 0 turns left
    p0 = np.array([0.3, -0.7, 0.4])
    centre = p0[:2] + R * np.array([-math.sin(p0[2]), math.cos(p0[2])])
    p = p0.copy()
    for k in range(1, 101):
        p = bicycle_step(p, steer, speed, L, 0.05)
        assert math.hypot(*(p[:2] - centre)) == pytest.approx(abs(R), abs=1e-9)
        # heading turned by (arc length) / R, and stays tangent to the circle
        assert wrap_angle(p[2] - p0[2] - speed * 0.05 * k / R) == pytest.approx(0.0, abs=1e-9)
        radial = p[:2] - centre
        assert np.dot(radial, [math.cos(p[2]), math.sin(p[2])]) == pytest.approx(0.0, abs=1e-9)


def test_bicycle_step_matches_the_ode_integrated_numerically():
    L = CAR.wheelbase_m
    for steer, speed in [(0.3, 1.0), (-0.1, -0.5), (0.0, 0.7), (1e-7, 0.4)]:
        def f(p, steer=steer, speed=speed):
            return np.array([speed * math.cos(p[2]), speed * math.sin(p[2]),
                             speed * math.tan(steer) / L])

        ref = _rk4([1.0, 2.0, -2.5], f, 1.3)
        got = bicycle_step(np.array([1.0, 2.0, -2.5]), steer, speed, L, 1.3)
        assert np.allclose(got[:2], ref[:2], atol=1e-9)
        assert wrap_angle(got[2] - ref[2]) == pytest.approx(0.0, abs=1e-9)


def test_unicycle_step_matches_the_ode_and_turns_in_place_at_zero_speed():
    for w, v in [(0.8, 0.5), (-1.5, 1.0), (0.0, 0.3)]:
        ref = _rk4([0.0, 0.0, 0.3], lambda p, w=w, v=v: np.array(
            [v * math.cos(p[2]), v * math.sin(p[2]), w]), 2.0)
        got = unicycle_step(np.array([0.0, 0.0, 0.3]), w, v, 2.0)
        assert np.allclose(got[:2], ref[:2], atol=1e-9)
        assert wrap_angle(got[2] - ref[2]) == pytest.approx(0.0, abs=1e-9)
    p = unicycle_step(np.array([1.0, 2.0, 0.0]), 1.0, 0.0, 0.5)
    assert np.allclose(p, [1.0, 2.0, 0.5])


def _cross_track(points, path_xy):
    """Largest distance of the points (P, 2) to the polyline (K, 2)."""
    a, b = path_xy[:-1], path_xy[1:]
    ab = b - a
    worst = 0.0
    for q in points:
        t = np.clip(((q - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-12), 0, 1)
        worst = max(worst, float(np.min(np.hypot(*(a + t[:, None] * ab - q).T))))
    return worst


def _drive(follower, poses, gears, start, cfg=CAR, ground=False, max_steps=3000, cusp_tol=None):
    """Close the loop with the exact vehicle model; returns the trajectory and the commands."""
    follower.set_path(poses, gears, cusp_tolerance_m=cusp_tol)
    p = np.array(start, dtype=np.float64)
    traj, cmds = [p], []
    for _ in range(max_steps):
        u, v = follower.control(p)
        if follower.done:
            break
        cmds.append((u, v))
        if ground:
            p = unicycle_step(p, u, v, cfg.control_dt_s)
        else:
            p = bicycle_step(p, u, v, cfg.wheelbase_m, cfg.control_dt_s)
        traj.append(p)
    assert follower.done, "the follower never finished"
    return np.array(traj), np.array(cmds)


def _check_end(traj, goal, pos_tol=0.1, yaw_tol=0.1):
    assert math.hypot(*(traj[-1, :2] - goal[:2])) < pos_tol
    assert abs(wrap_angle(traj[-1, 2] - goal[2])) < yaw_tol


def _check_limits(cmds, cfg=CAR):
    assert np.all(np.abs(cmds[:, 0]) <= cfg.max_steer_rad + 1e-12)
    assert np.all(cmds[:, 1] <= cfg.max_speed_mps + 1e-12)
    assert np.all(cmds[:, 1] >= -cfg.max_reverse_mps - 1e-12)


def test_follows_a_straight_line_forward_and_in_reverse():
    s = np.linspace(0.0, 3.0, 61)
    line = np.stack([s, 0 * s, 0 * s], axis=1)
    for gear, start in [(1, [0.0, 0.0, 0.0]), (-1, [3.0, 0.0, 0.0])]:
        poses = line if gear > 0 else line[::-1]
        traj, cmds = _drive(PathFollower(CAR), poses, np.full(61, gear, np.int8), start)
        _check_end(traj, poses[-1])
        _check_limits(cmds)
        assert _cross_track(traj[:, :2], poses[:, :2]) < 1e-6
        assert np.all(np.sign(cmds[:, 1]) == gear)
        assert np.max(np.abs(cmds[:, 1])) == pytest.approx(1.0)  # cruises at the limit
        assert abs(cmds[-1, 1]) < 0.4  # and brakes before the end


def test_converges_to_a_line_from_an_offset_start():
    s = np.linspace(0.0, 4.0, 81)
    poses = np.stack([s, 0 * s, 0 * s], axis=1)
    traj, cmds = _drive(PathFollower(CAR), poses, np.ones(81, np.int8), [0.0, 0.15, 0.2])
    _check_end(traj, poses[-1])
    _check_limits(cmds)
    late = traj[traj[:, 0] > 2.5]
    assert np.max(np.abs(late[:, 1])) < 0.02  # settled onto the line


def test_follows_an_arc_of_the_minimum_turning_radius():
    R = CAR.turning_radius_m
    th = np.linspace(0.0, math.pi, 120)
    poses = np.stack([R * np.sin(th), R * (1 - np.cos(th)), th], axis=1)
    traj, cmds = _drive(PathFollower(CAR), poses, np.ones(120, np.int8), [0.0, 0.0, 0.0])
    _check_end(traj, poses[-1])
    _check_limits(cmds)
    assert _cross_track(traj[:, :2], poses[:, :2]) < 0.02


def test_speed_on_an_arc_keeps_the_lateral_acceleration_within_its_limit():
    """v^2 tan(delta) / L <= max_lateral_accel_mps2 at every step; at the default limit the
    minimum-radius arc is driven at full speed (v^2 / r_min = 1.09 < 2 m/s^2)."""
    R = CAR.turning_radius_m
    th = np.linspace(0.0, math.pi, 120)
    poses = np.stack([R * np.sin(th), R * (1 - np.cos(th)), th], axis=1)
    for a_lat, cruise in [(2.0, 1.0), (0.5, math.sqrt(0.5 * R))]:
        cfg = RobotConfig(max_lateral_accel_mps2=a_lat)
        traj, cmds = _drive(PathFollower(cfg), poses, np.ones(120, np.int8), [0.0, 0.0, 0.0])
        _check_end(traj, poses[-1])
        lateral = cmds[:, 1] ** 2 * np.abs(np.tan(cmds[:, 0])) / cfg.wheelbase_m
        assert np.all(lateral <= a_lat + 1e-9)
        mid = cmds[len(cmds) // 3 : len(cmds) // 2, 1]  # on the arc, before braking
        assert np.median(mid) == pytest.approx(cruise, rel=0.05)


def test_follows_a_path_with_a_cusp_forward_then_reverse():
    s = np.linspace(0.0, 1.5, 31)
    fwd = np.stack([s, 0 * s, 0 * s], axis=1)
    p, rev = fwd[-1].copy(), []
    for _ in range(50):  # back up while steering: a feasible reverse arc
        p = bicycle_step(p, 0.25, -1.0, CAR.wheelbase_m, 0.03)
        rev.append(p)
    poses = np.vstack([fwd, rev])
    gears = np.array([1] * 30 + [-1] * 51, dtype=np.int8)
    traj, cmds = _drive(PathFollower(CAR), poses, gears, [0.0, 0.0, 0.0])
    _check_end(traj, poses[-1])
    _check_limits(cmds)
    assert _cross_track(traj[:, :2], poses[:, :2]) < 0.05
    # forward first, then reverse, and the car slows down into the cusp
    first_rev = int(np.argmax(cmds[:, 1] < 0))
    assert first_rev > 0 and np.all(cmds[:first_rev, 1] > 0) and np.all(cmds[first_rev:, 1] < 0)
    assert cmds[first_rev - 1, 1] < 0.5 * np.max(cmds[:first_rev, 1])
    # it turned around at the cusp: the farthest point reached is near the cusp pose
    assert np.max(traj[:, 0]) == pytest.approx(1.5, abs=0.1)


def test_done_without_path_and_after_a_single_pose():
    f = PathFollower(CAR)
    assert f.done and f.control(np.zeros(3)) == (0.0, 0.0)
    f.set_path(np.array([[0.02, 0.0, 0.0]]), np.array([1], np.int8))
    assert f.control(np.zeros(3)) == (0.0, 0.0) and f.done


def test_set_path_rejects_a_bad_cusp_tolerance():
    f = PathFollower(CAR)
    for bad in (0.0, -0.01, math.nan, math.inf):
        with pytest.raises(ValueError, match="cusp_tolerance_m"):
            f.set_path(_line(0.0, 1.0), np.ones(41, np.int8), cusp_tolerance_m=bad)


def test_set_path_rejects_bad_input():
    f = PathFollower(CAR)
    with pytest.raises(ValueError, match="poses"):
        f.set_path(np.zeros((3, 2)), np.ones(3, np.int8))
    with pytest.raises(ValueError, match="gears"):
        f.set_path(np.zeros((3, 3)), np.ones(2, np.int8))
    with pytest.raises(ValueError, match="gears"):
        f.set_path(np.zeros((3, 3)), np.array([1, 0, 1], np.int8))


def test_disk_follower_drives_an_l_shaped_path_forward():
    cfg = RobotConfig(kind="ground", lookahead_m=0.3)
    a = np.linspace(0.0, 3.0, 31)
    poses = np.vstack([np.stack([a, 0 * a, 0 * a], 1),
                       np.stack([3.0 + 0 * a[1:], a[1:], np.full(30, math.pi / 2)], 1)])
    gears = -np.ones(len(poses), np.int8)  # ignored by the disk
    traj, cmds = _drive(DiskFollower(cfg), poses, gears, [0.0, 0.0, 0.0], cfg=cfg, ground=True)
    assert math.hypot(*(traj[-1, :2] - poses[-1, :2])) < 0.1
    assert _cross_track(traj[:, :2], poses[:, :2]) < 0.2
    assert np.all(cmds[:, 1] > 0) and np.all(cmds[:, 1] <= cfg.max_speed_mps)
    assert np.all(np.abs(cmds[:, 0]) <= cfg.max_yaw_rate_radps)


def test_disk_follower_turns_around_to_a_goal_behind_it():
    cfg = RobotConfig(kind="ground")
    poses = np.array([[0.0, 0.0, 0.0], [-2.0, 0.0, math.pi]])
    traj, _ = _drive(DiskFollower(cfg), poses, np.ones(2, np.int8), [0.0, 0.0, 0.0], cfg=cfg,
                     ground=True)
    assert math.hypot(*(traj[-1, :2] - poses[-1, :2])) < 0.1
    assert np.max(traj[:, 0]) < 0.1  # turned (nearly) in place instead of driving away


def test_make_follower_picks_by_kind():
    assert isinstance(make_follower(CAR), PathFollower)
    assert isinstance(make_follower(RobotConfig(kind="ground")), DiskFollower)


def _polyline_path(corners, step=0.1):
    pts = [np.asarray(corners[0], dtype=np.float64)]
    for a, b in zip(corners[:-1], corners[1:], strict=True):
        a, b = np.asarray(a, float), np.asarray(b, float)
        n = max(1, int(round(np.hypot(*(b - a)) / step)))
        pts.extend(a + (b - a) * k / n for k in range(1, n + 1))
    xy = np.array(pts)
    return np.column_stack([xy, np.zeros(len(xy))])


def test_a_loop_whose_end_lies_behind_the_start_is_followed_to_the_end():
    # The end (0, 0.5) is "behind" the start along the last leg's direction: only the end's
    # neighbourhood may count as passing it, or the follower would stop at once.
    cfg = RobotConfig(kind="ground", lookahead_m=0.3)
    poses = _polyline_path([(0, 0), (2, 0), (2, 2), (0, 2), (0, 0.5)])
    traj, _ = _drive(DiskFollower(cfg), poses, np.ones(len(poses), np.int8), [0, 0, 0], cfg=cfg,
                     ground=True)
    assert math.hypot(*(traj[-1, :2] - [0.0, 0.5])) < 0.1
    assert traj[:, 0].max() > 1.8 and traj[:, 1].max() > 1.8  # it went round


def test_a_path_that_doubles_back_is_followed_out_and_back():
    cfg = RobotConfig(kind="ground", lookahead_m=0.3)
    poses = _polyline_path([(0, 0), (2, 0), (0.5, 0)])  # out and back on the same line
    traj, _ = _drive(DiskFollower(cfg), poses, np.ones(len(poses), np.int8), [0, 0, 0], cfg=cfg,
                     ground=True)
    assert traj[:, 0].max() == pytest.approx(2.0, abs=0.1)
    assert math.hypot(*(traj[-1, :2] - [0.5, 0.0])) < 0.1


def test_a_three_point_turn_with_two_cusps_ends_at_its_goal():
    L, lim = CAR.wheelbase_m, CAR.max_steer_rad
    p = np.zeros(3)
    poses, gears = [p], []
    for steer, length in [(lim, 1.0), (-lim, -0.8), (lim, 1.0), (0.0, 0.5)]:  # fwd, rev, fwd
        n = round(abs(length) / 0.05)
        for _ in range(n):
            p = bicycle_step(p, steer, math.copysign(1.0, length), L, abs(length) / n)
            poses.append(p)
            gears.append(1 if length > 0 else -1)
    gears.append(gears[-1])
    poses, gears = np.array(poses), np.array(gears, dtype=np.int8)
    traj, cmds = _drive(PathFollower(CAR), poses, gears, [0.0, 0.0, 0.0])
    _check_end(traj, poses[-1])
    _check_limits(cmds)
    # full-lock arcs leave no steering to correct with, and each cusp is declared reached within
    # the 0.05 m goal tolerance, so the next arc starts a little early
    assert _cross_track(traj[:, :2], poses[:, :2]) < 0.1
    # within the 1 cm cusp tolerance (what a multi-point turn is followed with) every arc
    # starts where it was planned to
    traj, _ = _drive(PathFollower(CAR), poses, gears, [0.0, 0.0, 0.0],
                     cusp_tol=CAR.cusp_tolerance_m)
    _check_end(traj, poses[-1])
    assert _cross_track(traj[:, :2], poses[:, :2]) < 0.02
    signs = np.sign(cmds[:, 1])
    assert np.count_nonzero(np.diff(signs)) == 2  # forward, reverse, forward


def _line(x0, x1, n=41):
    x = np.linspace(x0, x1, n)
    return np.column_stack([x, np.zeros(n), np.zeros(n)])


def _extend_at(x_switch, extension, gears):
    """Drive the 0 -> 1 m line; once past `x_switch`, extend it; the trajectory and commands."""
    f = PathFollower(CAR)
    f.set_path(_line(0.0, 1.0), np.ones(41, np.int8))
    p = np.zeros(3)
    traj, cmds, merged = [p], [], None
    for _ in range(3000):
        u, v = f.control(p)
        if f.done:
            break
        cmds.append((u, v))
        p = bicycle_step(p, u, v, CAR.wheelbase_m, CAR.control_dt_s)
        traj.append(p)
        if merged is None and p[0] >= x_switch:
            assert f.on_last_segment and np.allclose(f.end_pose, [1.0, 0.0, 0.0])
            will = f.continues(extension, gears)
            merged = f.extend(extension, gears)
            assert will == merged
    assert f.done
    return np.array(traj), np.array(cmds), merged


def test_an_extension_in_the_same_gear_drives_through_the_old_end_without_braking():
    traj, cmds, merged = _extend_at(0.4, _line(1.0, 2.0), np.ones(41, np.int8))
    assert merged
    assert traj[-1, 0] == pytest.approx(2.0, abs=0.1)
    near_joint = np.abs(traj[:-1, 0] - 1.0) < 0.2
    assert np.all(cmds[near_joint, 1] == pytest.approx(CAR.max_speed_mps))  # no braking there
    # without the extension the car brakes for x = 1 (0.32 m/s at the 5 cm goal tolerance)
    alone, alone_cmds = _drive(PathFollower(CAR), _line(0.0, 1.0), np.ones(41, np.int8),
                               [0.0, 0.0, 0.0])
    assert alone_cmds[-1, 1] < 0.4 * CAR.max_speed_mps


def test_an_extension_in_the_other_gear_stops_at_the_old_end_first():
    back = _line(1.0, 0.3, 29)
    traj, cmds, merged = _extend_at(0.4, back, -np.ones(29, np.int8))
    assert merged is False
    first_rev = int(np.argmax(cmds[:, 1] < 0))
    assert first_rev > 0
    assert cmds[first_rev - 1, 1] < 0.4 * CAR.max_speed_mps  # braked to the cusp
    assert np.max(traj[:, 0]) == pytest.approx(1.0, abs=0.1)
    assert traj[-1, 0] == pytest.approx(0.3, abs=0.1)


def test_extend_rejects_an_extension_away_from_the_end_and_a_finished_path():
    f = PathFollower(CAR)
    with pytest.raises(ValueError, match="no path"):
        f.extend(_line(1.0, 2.0), np.ones(41, np.int8))
    f.set_path(_line(0.0, 1.0), np.ones(41, np.int8))
    with pytest.raises(ValueError, match="end pose"):
        f.extend(_line(1.2, 2.0), np.ones(41, np.int8))


def _shuttle(x0: float, n_legs: int, leg_m: float = 0.5):
    """A straight shuttle from (x0, 0) heading +x: n_legs legs of leg_m, forward first, every
    2.5 cm, a cusp between legs; (poses, gears)."""
    xs, gears, x, g = [x0], [], x0, 1
    for _ in range(n_legs):
        for _ in range(round(leg_m / 0.025)):
            x += g * 0.025
            xs.append(x)
            gears.append(g)
        g = -g
    gears.append(gears[-1])
    return np.column_stack([xs, np.zeros(len(xs)), np.zeros(len(xs))]), np.array(gears, np.int8)


@pytest.mark.parametrize("first_tol, then_tol", [(None, 0.01), (0.01, None)])
def test_an_extension_keeps_its_own_cusp_tolerance(first_tol, then_tol):
    """Each cusp is reached within the tolerance of the path that brought it: a robot 3 cm
    short of a cusp moves on to the next leg under the 5 cm goal tolerance and not under 1 cm,
    for the cusps of the path set and of the path appended by `extend` alike (with one
    tolerance for the whole path, the appended cusps took the first path's)."""
    f = PathFollower(CAR)
    first, g1 = _shuttle(0.0, 3)  # cusps at x = 0.5 and 0.0; ends at 0.5 heading forward
    f.set_path(first, g1, cusp_tolerance_m=first_tol)
    then, g2 = _shuttle(0.5, 3)  # forward on: merged; cusps at 1.0 and 0.5
    assert f.extend(then, g2, cusp_tolerance_m=then_tol) is True
    tols = {None: CAR.goal_tolerance_m, 0.01: 0.01}
    cusps = [(0.5, +1, first_tol), (0.0, -1, first_tol), (1.0, +1, then_tol), (0.5, -1, then_tol)]
    for k, (x, g, tol) in enumerate(cusps):
        assert f._seg == k
        short = x - g * 0.03  # 3 cm before the cusp in the direction of motion
        f.control(np.array([short, 0.0, 0.0]))
        assert f._seg == (k + 1 if tols[tol] > 0.03 else k), (k, tol)
        f.control(np.array([x, 0.0, 0.0]))  # at the cusp: the next leg, whatever the tolerance
        assert f._seg == k + 1
    with pytest.raises(ValueError, match="cusp_tolerance_m"):
        f.extend(then[-1:], g2[-1:], cusp_tolerance_m=0.0)


def test_remaining_poses_run_from_the_car_to_the_end_of_an_extended_path():
    f = PathFollower(CAR)
    f.set_path(_line(0.0, 1.0), np.ones(41, np.int8))
    f.control(np.array([0.6, 0.0, 0.0]))
    f.extend(_line(1.0, 0.5, 21), -np.ones(21, np.int8))  # a cusp at x = 1
    rest = f.remaining_poses()
    # from the start of the piece the car is on (x = 0.575) to 1.0 every 2.5 cm, then back
    assert rest[0, 0] == pytest.approx(0.575) and rest[-1, 0] == pytest.approx(0.5)
    assert np.max(rest[:, 0]) == pytest.approx(1.0)
    assert len(rest) == 18 + 20  # the cusp pose once
