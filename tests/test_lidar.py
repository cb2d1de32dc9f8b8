"""The lidar against closed-form ranges and against pymunk's segment queries (the reference)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pymunk
import pytest

from carexplore.config import RobotConfig, Scenario, SensorConfig
from carexplore.sim.lidar import Lidar, beam_angles, cast_rays, pymunk_ranges
from carexplore.sim.scenario import load_scenario
from carexplore.sim.world import SENSOR_FILTER, World


def _world(walls, start=(0.0, 0.0, 0.0), sensor=None, robot=None, bounds=(-10, -10, 10, 10)):
    sc = Scenario(name="t", source=Path("t.toml"), bounds_m=bounds,
                  walls=tuple(np.asarray(w, dtype=np.float64) for w in walls), start_pose=start,
                  robot=robot or RobotConfig(), sensor=sensor or SensorConfig(mount_x_m=0.0))
    return World(sc)


def test_beam_angles_span_the_field_of_view():
    a = beam_angles(SensorConfig())
    assert a.shape == (920,)
    assert a[0] == pytest.approx(-math.radians(115)) and a[-1] == pytest.approx(math.radians(115))
    assert np.allclose(np.diff(a), math.radians(230) / 919)
    full = beam_angles(SensorConfig(fov_rad=2 * math.pi, n_beams=180))
    assert full[0] == pytest.approx(-math.pi)
    assert np.allclose(np.diff(full), 2 * math.pi / 180)  # no beam repeated at +-pi


def test_a_wall_at_x_2_is_seen_at_2_over_cos_theta():
    # One long wall at x = 2; from the origin a beam at angle theta hits it at 2 / cos(theta).
    w = _world([[[2.0, -50.0], [2.0, 50.0]]], sensor=SensorConfig(mount_x_m=0.0, range_m=10.0,
                                                                  n_beams=361))
    scan = Lidar(w.scenario.sensor).scan(w)
    th = scan.angles_rad
    expect = np.where(np.cos(th) > 0.2, 2.0 / np.maximum(np.cos(th), 1e-12), 10.0)
    expect = np.minimum(expect, 10.0)
    hit = expect < 10.0
    assert np.allclose(scan.ranges_m[hit], expect[hit], atol=1e-12)
    assert np.array_equal(scan.is_max, ~hit)
    assert np.allclose(scan.points_xy[hit, 0], 2.0, atol=1e-12)


def test_a_rotated_and_offset_sensor_sees_a_circle_of_walls_at_the_same_distance():
    # A regular 720-gon of circumradius 2 around (1, 1); a sensor at its centre with any yaw sees
    # every beam hit between the apothem and the circumradius.
    k = np.arange(721) * 2 * math.pi / 720
    ring = np.stack([1 + 2 * np.cos(k), 1 + 2 * np.sin(k)], axis=1)
    sensor = SensorConfig(mount_x_m=0.3, mount_y_m=-0.2, mount_yaw_rad=0.7)
    # the robot pose puts the sensor exactly at (1, 1)
    yaw = 0.4
    c, s = math.cos(yaw), math.sin(yaw)
    start = (1 - (c * 0.3 + s * 0.2), 1 - (s * 0.3 - c * 0.2), yaw)
    w = _world([ring], start=start, sensor=sensor)
    origin = w.sensor_pose()
    assert np.allclose(origin, [1.0, 1.0, yaw + 0.7])
    scan = Lidar(sensor).scan(w)
    assert not scan.is_max.any()
    assert np.all(scan.ranges_m <= 2.0 + 1e-12)
    assert np.all(scan.ranges_m >= 2.0 * math.cos(math.pi / 720) - 1e-12)
    first = yaw + 0.7 - math.radians(115)  # the first beam, in the world frame
    assert scan.angles_rad[0] == pytest.approx(first)


def test_max_range_returns_are_marked_with_range_m():
    w = _world([[[5.0, -1.0], [5.0, 1.0]]])
    scan = Lidar(w.scenario.sensor).scan(w)
    assert scan.is_max.all()
    assert np.all(scan.ranges_m == 3.0)
    assert np.allclose(np.hypot(*scan.points_xy.T), 3.0)


def _agree_with_pymunk(world, rng, n_poses):
    lid = Lidar(world.scenario.sensor)
    x0, y0, x1, y1 = world.scenario.bounds_m
    checked = 0
    while checked < n_poses:
        pose = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1), rng.uniform(-math.pi, math.pi)])
        world.set_pose(pose)
        scan = lid.scan(world)
        ref = pymunk_ranges(world.space, scan.origin[:2], scan.angles_rad,
                            world.scenario.sensor.range_m, SENSOR_FILTER)
        assert np.allclose(scan.ranges_m, ref, rtol=0, atol=1e-6)
        assert np.array_equal(scan.is_max, ref >= world.scenario.sensor.range_m)
        checked += 1


@pytest.mark.parametrize("name", ["lab", "office", "synthetic18"])
def test_numba_ranges_agree_with_pymunk_segment_queries(name):
    sc = load_scenario(name)
    sc = Scenario(**{**sc.__dict__, "sensor": SensorConfig(**{**sc.sensor.__dict__,
                                                              "noise_std_m": 0.0})})
    _agree_with_pymunk(World(sc), np.random.default_rng(7), 15)


def test_the_robot_body_does_not_block_its_lidar():
    # The lidar sits inside the car's box; the body is a shape in the space, yet every beam of a
    # car in open space is a max-range return, and pymunk (filtered) agrees.
    w = _world([[[9.0, -9.0], [9.0, 9.0]]], sensor=SensorConfig(mount_x_m=0.15))
    scan = Lidar(w.scenario.sensor).scan(w)
    assert scan.is_max.all()
    ref = pymunk_ranges(w.space, scan.origin[:2], scan.angles_rad, 3.0, SENSOR_FILTER)
    assert np.all(ref == 3.0)
    unfiltered = pymunk_ranges(w.space, scan.origin[:2], scan.angles_rad, 3.0,
                               pymunk.ShapeFilter())
    assert np.all(unfiltered < 0.5)  # without the filter the body would block every beam


def test_noise_is_seeded_and_has_the_configured_spread():
    sensor = SensorConfig(mount_x_m=0.0, range_m=10.0, noise_std_m=0.05, n_beams=2000,
                          fov_rad=math.radians(60))
    w = _world([[[2.0, -50.0], [2.0, 50.0]]], sensor=sensor)
    a = Lidar(sensor, seed=3).scan(w)
    b = Lidar(sensor, seed=3).scan(w)
    c = Lidar(sensor, seed=4).scan(w)
    assert np.array_equal(a.ranges_m, b.ranges_m)
    assert not np.array_equal(a.ranges_m, c.ranges_m)
    err = a.ranges_m - 2.0 / np.cos(a.angles_rad)
    assert abs(err.mean()) < 0.005 and err.std() == pytest.approx(0.05, rel=0.1)
    assert np.all(a.ranges_m >= 0) and np.all(a.ranges_m <= 10.0)
    # max-range returns stay exact
    w2 = _world([[[20.0, -1.0], [20.0, 1.0]]], sensor=sensor)
    assert np.all(Lidar(sensor, seed=3).scan(w2).ranges_m == 10.0)


def test_cast_rays_ignores_far_segments_and_validates():
    segs = np.array([[[1.0, -1.0], [1.0, 1.0]], [[50.0, -1.0], [50.0, 1.0]]])
    r = cast_rays(np.zeros(2), np.array([0.0, math.pi]), 3.0, segs)
    assert np.allclose(r, [1.0, 3.0])
    with pytest.raises(ValueError, match="range_m"):
        cast_rays(np.zeros(2), np.zeros(1), -1.0, segs)
