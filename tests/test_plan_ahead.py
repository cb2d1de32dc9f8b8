"""Planning ahead of a path's end (`Explorer._plan_ahead`): the next plan starts from the end
pose while the car still drives toward it, a path in the same gear continues without a stop, and
a decision without a path waits for the end, where it is taken as if planned there. A scripted
strategy stands in for the MI rule, so that what is checked is the loop alone."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from carexplore.explore.loop import Explorer
from carexplore.explore.strategies import Decision
from carexplore.sim.scenario import load_scenario

ROOM = """
name = "long_room"
duration_s = 30.0
[world]
bounds_m = [-0.25, -0.25, 6.25, 2.75]
[[world.walls]]
polyline = [[0.0, 0.0], [6.0, 0.0], [6.0, 2.5], [0.0, 2.5], [0.0, 0.0]]
[start]
x = 0.8
y = 1.25
yaw_deg = 0.0
[robot]
kind = "car"
[map]
logodds_min = -12.0
"""


class _Scripted:
    """Straight legs of `legs_m` metres from the pose each plan starts from (forward for > 0,
    reverse for < 0), then no path; records where each plan started and where the car was."""

    uses_tree = True

    def __init__(self, legs_m: list[float]) -> None:
        self.legs = list(legs_m)
        self.calls: list[tuple[np.ndarray, np.ndarray]] = []

    def recovered(self, ex: Explorer) -> None:
        pass

    def plan(self, ex: Explorer) -> Decision:
        start = ex.plan_pose().copy()
        self.calls.append((start, ex.world.pose.copy()))
        if not self.legs:
            return Decision(kind="none")
        leg = self.legs.pop(0)
        n = int(round(abs(leg) / 0.05)) + 1
        s = np.linspace(0.0, leg, n)
        poses = np.column_stack([start[0] + s, np.full(n, start[1]), np.full(n, start[2])])
        gears = np.full(n, 1 if leg > 0 else -1, dtype=np.int8)
        return Decision(poses, gears, kind="local")

    def path_still_valid(self, ex: Explorer, poses: np.ndarray) -> bool:
        return True


def _explorer(tmp_path, legs, plan_ahead=True):
    p = tmp_path / "long_room.toml"
    flag = f"[planner]\nplan_ahead = {str(plan_ahead).lower()}\n[map]"
    p.write_text(textwrap.dedent(ROOM).replace("[map]", flag))
    ex = Explorer(load_scenario(p), "approx-fsmi", 0)
    assert ex.scenario.planner.plan_ahead is plan_ahead
    ex.strategy = _Scripted(legs)
    return ex


def _run(ex: Explorer, until_replans: int, max_steps: int = 2000):
    """Step until the strategy has been asked `until_replans` times and the path is done; the
    (x, commanded speed) of every control step."""
    speeds = []
    control = ex.follower.control

    def spy(pose):
        steer, v = control(pose)
        speeds.append((float(pose[0]), v))
        return steer, v

    ex.follower.control = spy
    for _ in range(max_steps):
        ex.step()
        if len(ex.strategy.calls) >= until_replans and ex._path is None:
            break
    return np.array(speeds)


def test_a_forward_path_planned_ahead_continues_through_the_old_end_at_speed(tmp_path):
    ex = _explorer(tmp_path, [1.5, 1.5])
    speeds = _run(ex, 3)
    calls = ex.strategy.calls
    assert len(calls) == 3 and ex.replans == 3
    x0 = 0.8
    # plans 2 and 3 started at the end of the path before, while the car was still short of it
    for k, end_x in [(1, x0 + 1.5), (2, x0 + 3.0)]:
        start, car = calls[k]
        assert start[0] == pytest.approx(end_x, abs=1e-9)
        assert 0.0 < start[0] - car[0] <= 0.6  # within a braking distance (0.5 m at 1 m/s^2)
    # at the first joint the car drove on at full speed; it braked only for the last end
    joint = np.abs(speeds[:, 0] - (x0 + 1.5)) < 0.2
    assert joint.any() and np.all(speeds[joint, 1] == pytest.approx(1.0))
    assert speeds[-1, 1] < 0.4
    assert ex.world.pose[0] == pytest.approx(x0 + 3.0, abs=0.1)
    # the third plan had no path: it waited for the end and was taken there, not asked again
    assert ex.empty_replans == 1 and ex.world.collisions == 0


def test_a_reverse_path_planned_ahead_is_dropped_and_the_end_planned_again_there(tmp_path):
    """The car stops at the end for the cusp either way: the end is planned again on the
    fresher map, from where the car stopped."""
    ex = _explorer(tmp_path, [1.5, -1.0, -1.0])
    speeds = _run(ex, 4)
    calls = ex.strategy.calls
    start, car = calls[1]
    assert start[0] == pytest.approx(2.3, abs=1e-9) and car[0] < 2.3  # ahead, then dropped
    start, car = calls[2]
    assert np.array_equal(start, car) and car[0] == pytest.approx(2.3, abs=0.06)
    first_rev = int(np.argmax(speeds[:, 1] < 0))
    assert first_rev > 0 and speeds[first_rev - 1, 1] < 0.4  # braked to the end
    assert ex.world.pose[0] == pytest.approx(car[0] - 1.0, abs=0.1)


def test_a_recovery_manoeuvre_is_not_planned_ahead_of(tmp_path):
    ex = _explorer(tmp_path, [1.5])
    ex.start()
    line = np.column_stack([np.linspace(0.8, 0.4, 9), np.full(9, 1.25), np.zeros(9)])
    ex._set_path(line, -np.ones(9, dtype=np.int8), recovering=True)
    for _ in range(200):
        ex.step()
        if ex.strategy.calls:
            break
    start, car = ex.strategy.calls[0]
    assert np.array_equal(start, car)  # planned from where the car stopped
    assert car[0] == pytest.approx(0.4, abs=0.06)


def test_with_plan_ahead_off_the_car_stops_at_every_end_and_plans_there(tmp_path):
    ex = _explorer(tmp_path, [1.5, 1.5], plan_ahead=False)
    speeds = _run(ex, 3)
    for start, car in ex.strategy.calls:
        assert np.array_equal(start, car)
    assert ex.strategy.calls[1][1][0] == pytest.approx(2.3, abs=0.06)
    joint = np.abs(speeds[:, 0] - 2.3) < 0.05
    assert joint.any() and np.min(speeds[joint, 1]) < 0.4  # braked for the first end
