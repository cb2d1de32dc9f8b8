"""Scenario loading: the shipped worlds, the paper's defaults, degrees to radians, and every kind
of bad file rejected with one line that names the file and the key."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from carexplore.config import MapConfig, MIConfig, RobotConfig, SensorConfig
from carexplore.errors import ScenarioError, UserError
from carexplore.sim.rosmap import parse_map_yaml
from carexplore.sim.scenario import (
    DEFAULT_WALL_THICKNESS_M,
    box_polyline,
    list_scenarios,
    load_scenario,
)

MAPS = Path(__file__).resolve().parent.parent / "worlds" / "maps"

GOOD = """\
name = "tiny"
duration_s = 60.0
[world]
bounds_m = [-0.5, -0.5, 5.5, 4.5]
[[world.walls]]
polyline = [[0.0, 0.0], [5.0, 0.0], [5.0, 4.0], [0.0, 4.0], [0.0, 0.0]]
[[world.boxes]]
center = [3.5, 2.0]
size = [1.0, 1.0]
yaw_deg = 45.0
[start]
x = 1.0
y = 1.0
yaw_deg = 90.0
[sensor]
fov_deg = 180.0
range_m = 4.0
[robot]
max_steer_deg = 20.0
"""


def _write(tmp_path: Path, text: str, name: str = "w.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _rejects(path, *fragments):
    """Loading raises a one-line ScenarioError that names the file and each fragment."""
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert str(path) in msg
    for f in fragments:
        assert f in msg, msg
    return msg


# --------------------------------------------------------------------------- good files


def test_a_good_file_loads_with_degrees_converted(tmp_path):
    sc = load_scenario(_write(tmp_path, GOOD))
    assert sc.name == "tiny" and sc.duration_s == 60.0
    assert sc.start_pose == pytest.approx((1.0, 1.0, math.pi / 2))
    assert sc.sensor.fov_rad == pytest.approx(math.pi) and sc.sensor.range_m == 4.0
    assert sc.robot.max_steer_rad == pytest.approx(math.radians(20.0))
    # The 4-segment room wall becomes 4 slabs of the default thickness, then the box: all solid.
    assert len(sc.walls) == 5 and sc.solids == (0, 1, 2, 3, 4)
    assert np.array_equal(sc.walls[4][0], sc.walls[4][-1])  # boxes are closed polylines
    assert sc.walls[4][:, 0].max() == pytest.approx(3.5 + math.sqrt(0.5))  # rotated 45 deg
    t = DEFAULT_WALL_THICKNESS_M
    # The first slab is the wall y = 0 from x = 0 to 5, lengthened by t/2 at both ends.
    assert sc.walls[0][:, 0].min() == pytest.approx(-t / 2) and sc.walls[0][
        :, 0
    ].max() == pytest.approx(5 + t / 2)
    assert sc.walls[0][:, 1].min() == pytest.approx(-t / 2) and sc.walls[0][
        :, 1
    ].max() == pytest.approx(t / 2)


def test_thin_walls_on_request(tmp_path):
    sc = load_scenario(_write(tmp_path, GOOD.replace("[world]", "[world]\nwall_thickness_m = 0.0")))
    assert len(sc.walls) == 2 and sc.solids == (1,)
    _rejects(
        _write(tmp_path, GOOD.replace("[world]", "[world]\nwall_thickness_m = -0.1")),
        "world.wall_thickness_m",
    )
    assert sc.map == MapConfig() and sc.mi == MIConfig()  # untouched sections: defaults


def test_name_defaults_to_the_file_stem_and_polygons_close(tmp_path):
    text = (
        GOOD.replace('name = "tiny"\n', "")
        + """
[[world.polygons]]
points = [[1.0, 2.5], [2.0, 2.5], [1.5, 3.5]]
"""
    )
    sc = load_scenario(_write(tmp_path, text, "my_world.toml"))
    assert sc.name == "my_world"
    tri = sc.walls[-1]
    assert tri.shape == (4, 2) and np.array_equal(tri[0], tri[-1])
    assert sc.solids == tuple(range(len(sc.walls)))  # wall slabs, the box, the triangle


def test_box_polyline_corners():
    p = box_polyline((1.0, 2.0), (2.0, 1.0), math.pi / 2)
    assert p.shape == (5, 2) and np.array_equal(p[0], p[-1])
    assert np.allclose(np.sort(p[:4, 0]), [0.5, 0.5, 1.5, 1.5])
    assert np.allclose(np.sort(p[:4, 1]), [1.0, 1.0, 3.0, 3.0])


def test_lab_has_the_papers_values():
    sc = load_scenario("lab")
    assert sc.name == "lab" and sc.duration_s == 180.0
    assert sc.sensor.fov_rad == pytest.approx(math.radians(230.0))
    assert sc.sensor.range_m == 3.0 and sc.sensor.n_beams == 920
    assert sc.map.resolution_m == 0.05
    assert sc.map.delta_occ == 1.5 and sc.map.delta_emp == pytest.approx(1 / 1.5)
    assert sc.mi.sigma_m == 0.05 and sc.mi.delta == 3 and sc.mi.beams_per_location == 50
    assert sc.mi.pose_spacing_m == 0.2
    r = sc.robot
    assert r.kind == "car" and (r.length_m, r.width_m) == (0.55, 0.30)
    assert r.wheelbase_m == 0.325 and r.max_steer_rad == pytest.approx(0.34, abs=1e-6)
    assert r.turning_radius_m == pytest.approx(0.92, abs=0.01)
    assert r.max_speed_mps == 1.0 and r.max_reverse_mps == 1.0


def test_synthetic18_is_the_section_vi_b_setup():
    sc = load_scenario("synthetic18")
    assert sc.robot.kind == "ground"
    assert sc.bounds_m == (0.0, 0.0, 18.0, 18.0) and sc.map.resolution_m == 0.1
    s = sc.sensor
    assert s.fov_rad == pytest.approx(2 * math.pi) and s.n_beams == 180 and s.range_m == 5.0
    assert s.noise_std_m == 0.05 and sc.mi.sigma_m == 0.05
    assert 0.0 < sc.stop_entropy_fraction < 1.0


def test_the_dataclass_defaults_are_the_papers():
    assert SensorConfig().fov_rad == pytest.approx(math.radians(230))
    assert MIConfig().sigma_m == 0.05 and MapConfig().delta_occ == 1.5
    assert RobotConfig().turning_radius_m == pytest.approx(0.92, abs=0.01)


@pytest.mark.parametrize("name", list_scenarios())
def test_every_shipped_world_loads(name):
    sc = load_scenario(name)
    assert sc.name == name and sc.source.is_file()
    assert all(w.ndim == 2 and w.shape[1] == 2 and len(w) >= 2 for w in sc.walls)


def test_a_path_and_a_name_give_the_same_scenario():
    by_name = load_scenario("warehouse")
    by_path = load_scenario(str(by_name.source))
    assert by_path.start_pose == by_name.start_pose and len(by_path.walls) == len(by_name.walls)


# --------------------------------------------------------------------------- bad files


def test_unknown_scenario_name_lists_the_available_ones():
    with pytest.raises(ScenarioError) as info:
        load_scenario("no_such_world")
    msg = str(info.value)
    assert "no_such_world" in msg and "lab" in msg and "synthetic18" in msg
    assert isinstance(info.value, UserError) and isinstance(info.value, ValueError)


def test_missing_file(tmp_path):
    _rejects(tmp_path / "gone.toml", "no such")


def test_a_relative_path_also_looks_in_worlds():
    assert load_scenario("lab.toml").name == "lab"
    assert load_scenario("maps/office.yaml").name == "office"


@pytest.mark.parametrize(
    "text, key",
    [
        (GOOD + "speeed = 1\n", "speeed"),  # lands in [robot]: robot.speeed
        ("speeed = 1\n" + GOOD, "speeed"),
        (GOOD.replace("range_m = 4.0", "rnage_m = 4.0"), "sensor.rnage_m"),
        (GOOD.replace("center = [3.5, 2.0]", "centre = [3.5, 2.0]"), "world.boxes[0].centre"),
        (GOOD.replace("[start]\n", "[start]\nz = 0.0\n"), "start.z"),
        (GOOD + "[sensr]\nrange_m = 3.0\n", "sensr"),
    ],
)
def test_unknown_keys_are_rejected(tmp_path, text, key):
    msg = _rejects(_write(tmp_path, text), key, "unknown key")
    assert "known:" in msg


def test_radian_keys_must_be_written_in_degrees(tmp_path):
    _rejects(
        _write(tmp_path, GOOD.replace("fov_deg = 180.0", "fov_rad = 3.14")),
        "sensor.fov_rad",
        "fov_deg",
    )


@pytest.mark.parametrize(
    "old, new, key, words",
    [
        ("range_m = 4.0", "range_m = -4.0", "sensor.range_m", "> 0"),
        ("duration_s = 60.0", "duration_s = 0.0", "duration_s", "> 0"),
        ("max_steer_deg = 20.0", "max_steer_deg = 95.0", "robot.max_steer_rad", "must be in"),
        ("fov_deg = 180.0", "fov_deg = 400.0", "sensor.fov_rad", "must be in"),
        ("[robot]", "[map]\ndelta_occ = 0.9\n[robot]", "map.delta_occ", "> 1"),
        ("[robot]", '[mi]\nmethod = "fastest"\n[robot]', "mi.method", "approx-fsmi"),
        ("[robot]", '[robot]\nkind = "boat"', "robot.kind", "car, ground"),
        ("[robot]", "[robot]\nlength_m = 0.3", "robot.length_m", "shorter"),
        ("[robot]", "[map]\np_free = 0.4\np_occupied = 0.6\n[robot]", "", "OK"),
    ],
)
def test_out_of_range_values_are_rejected(tmp_path, old, new, key, words):
    text = GOOD.replace(old, new)
    if words == "OK":  # a consistent edge case loads
        load_scenario(_write(tmp_path, text))
        return
    _rejects(_write(tmp_path, text), key, words)


@pytest.mark.parametrize(
    "old, new, key, words",
    [
        ("range_m = 4.0", 'range_m = "four"', "sensor.range_m", "expected a number"),
        ("[robot]", "[sensor_extra]", "sensor_extra", "unknown key"),
        ("[robot]", "[robot]\nkind = 3", "robot.kind", "expected a string"),
        ('name = "tiny"', "seed = 1.5", "seed", "expected an integer"),
        ('name = "tiny"', "seed = true", "seed", "expected an integer"),
        ("range_m = 4.0", "n_beams = 10.5", "sensor.n_beams", "expected an integer"),
        ("x = 1.0", 'x = "1"', "start.x", "expected a number"),
        ("size = [1.0, 1.0]", "size = [1.0]", "world.boxes[0].size", "[x, y]"),
        ("size = [1.0, 1.0]", "size = [1.0, -1.0]", "world.boxes[0].size", "positive"),
        (
            "[[world.walls]]\npolyline = [[0.0, 0.0], [5.0, 0.0],",
            "[[world.walls]]\npolyline = [[0.0, 0.0], [0.0, 0.0], [5.0, 0.0],",
            "world.walls[0].polyline[1]",
            "zero-length",
        ),
        (
            "bounds_m = [-0.5, -0.5, 5.5, 4.5]",
            "bounds_m = [5.5, -0.5, -0.5, 4.5]",
            "world.bounds_m",
            "xmin < xmax",
        ),
        ("bounds_m = [-0.5, -0.5, 5.5, 4.5]", "bounds_m = 3", "world.bounds_m", "expected"),
        ('name = "tiny"', 'name = "tiny"\nmi = 3', "mi", "expected a table"),
    ],
)
def test_wrong_types_and_shapes_are_rejected(tmp_path, old, new, key, words):
    assert old in GOOD
    _rejects(_write(tmp_path, GOOD.replace(old, new)), key, words)


def test_invalid_toml_is_rejected(tmp_path):
    _rejects(_write(tmp_path, GOOD + "[start\n"), "not valid TOML")


def test_a_byte_order_mark_and_crlf_lines_load_and_non_utf8_is_rejected(tmp_path):
    p = tmp_path / "win.toml"
    p.write_bytes(b"\xef\xbb\xbf" + GOOD.replace("\n", "\r\n").encode())
    a, b = load_scenario(p), load_scenario(_write(tmp_path, GOOD))
    assert (a.name, a.bounds_m, a.start_pose, a.duration_s) == (
        b.name, b.bounds_m, b.start_pose, b.duration_s)
    assert all(np.array_equal(u, v) for u, v in zip(a.walls, b.walls, strict=True))
    q = tmp_path / "latin.toml"
    q.write_bytes(b"# caf\xe9\n" + GOOD.encode())
    _rejects(q, "not UTF-8 text")


def test_missing_bounds_and_start(tmp_path):
    _rejects(
        _write(tmp_path, GOOD.replace("bounds_m = [-0.5, -0.5, 5.5, 4.5]\n", "")),
        "world.bounds_m",
        "missing",
    )
    no_start = GOOD.replace("[start]\nx = 1.0\ny = 1.0\nyaw_deg = 90.0\n", "")
    _rejects(_write(tmp_path, no_start), "start", "missing")
    _rejects(_write(tmp_path, GOOD.replace("y = 1.0\n", "")), "start.y", "missing")


@pytest.mark.parametrize(
    "x, y, yaw, words",
    [
        (3.5, 2.0, 0.0, "inside a wall"),  # wholly inside the solid box
        (4.9, 2.0, 0.0, "touches"),  # overlapping the room's outline
        (3.0, 2.0, 0.0, "touches"),  # the car's front in the box
        (9.0, 2.0, 0.0, "outside world.bounds_m"),
    ],
)
def test_a_start_inside_or_touching_a_wall_is_rejected(tmp_path, x, y, yaw, words):
    text = GOOD.replace("x = 1.0\ny = 1.0\nyaw_deg = 90.0", f"x = {x}\ny = {y}\nyaw_deg = {yaw}")
    _rejects(_write(tmp_path, text), "start", words)


# --------------------------------------------------------------------------- ROS maps


def _ros_toml(tmp_path, yaml_name="m.yaml", start="[start]\nx = 0.0\ny = 0.5\n"):
    return _write(tmp_path, f'[world]\nmap = "{yaml_name}"\n{start}')


def _copy_map(tmp_path, yaml_text=None):
    (tmp_path / "office.pgm").write_bytes((MAPS / "office.pgm").read_bytes())
    text = yaml_text if yaml_text is not None else (MAPS / "office.yaml").read_text()
    (tmp_path / "m.yaml").write_text(text)
    return tmp_path / "m.yaml"


def test_a_companion_toml_loads_the_map_with_or_without_a_start(tmp_path):
    _copy_map(tmp_path)
    sc = load_scenario(_ros_toml(tmp_path))
    assert sc.start_pose == (0.0, 0.5, 0.0) and sc.bounds_m == (-1.0, -0.5, 7.0, 5.5)
    auto = load_scenario(_ros_toml(tmp_path, start=""))
    assert auto.start_pose == load_scenario(tmp_path / "m.yaml").start_pose


def test_a_missing_image_is_rejected(tmp_path):
    y = _copy_map(tmp_path)
    (tmp_path / "office.pgm").unlink()
    _rejects(y, "image", "no such file", "office.pgm")
    # through a companion TOML the message names the yaml that lacks its image
    with pytest.raises(ScenarioError, match=r"m\.yaml: image: no such file"):
        load_scenario(_ros_toml(tmp_path))


def test_a_missing_map_yaml_is_rejected(tmp_path):
    _rejects(_ros_toml(tmp_path, "nope.yaml"), "world.map", "no such file")


def test_a_ros_start_on_a_non_free_pixel_is_rejected(tmp_path):
    _copy_map(tmp_path)
    # (-0.9, 0.5) is in the unknown band outside the walls: no wall touches a car there
    _rejects(
        _ros_toml(tmp_path, start="[start]\nx = -0.9\ny = 2.5\nyaw_deg = 90.0\n"),
        "start",
        "free pixel",
    )


@pytest.mark.parametrize(
    "old, new, key",
    [
        ("resolution: 0.05", "resolution: -0.05", "resolution"),
        ("origin: [-1.0, -0.5, 0.0]", "origin: [-1.0, -0.5, 0.3]", "origin"),
        ("origin: [-1.0, -0.5, 0.0]", "origin: [-1.0, 0.0]", "origin"),
        ("negate: 0", "negate: 2", "negate"),
        ("free_thresh: 0.196", "free_thresh: 0.9", "free_thresh"),
        ("mode: trinary", "mode: raw", "mode"),
        ("mode: trinary", "modus: trinary", "modus"),
        ("resolution: 0.05\n", "", "resolution"),
        ("resolution: 0.05", "resolution: fine", "resolution"),
    ],
)
def test_bad_map_yaml_is_rejected(tmp_path, old, new, key):
    text = (MAPS / "office.yaml").read_text()
    assert old in text
    y = _copy_map(tmp_path, text.replace(old, new))
    _rejects(y, key)


def test_a_corrupt_image_is_rejected(tmp_path):
    y = _copy_map(tmp_path)
    (tmp_path / "office.pgm").write_bytes(b"P7\n1 1\n255\n\x00")
    _rejects(y, "image", "cannot read")


def test_parse_map_yaml_handles_comments_and_quotes(tmp_path):
    p = tmp_path / "x.yaml"
    p.write_text(
        '# a map\nimage: "my #1 map.pgm"  # the image\nresolution: 0.1\n'
        "origin: [ -2, 3.5, 0 ]\nnegate: 0\n\nfree_thresh: 0.2\noccupied_thresh: 0.6\n"
    )
    d = parse_map_yaml(p)
    assert d == {
        "image": "my #1 map.pgm",
        "resolution": 0.1,
        "origin": [-2, 3.5, 0],
        "negate": 0,
        "free_thresh": 0.2,
        "occupied_thresh": 0.6,
    }


def _same_map_as_office(y):
    from carexplore.sim.rosmap import load_ros_map

    got, want = load_ros_map(y), load_ros_map(MAPS / "office.yaml")
    assert np.array_equal(got.free, want.free) and np.array_equal(got.floor, want.floor)
    assert got.origin_xy_m == want.origin_xy_m and got.resolution_m == want.resolution_m


def test_map_yaml_as_python_tools_and_generators_write_it(tmp_path):
    """The spellings map_server (yaml-cpp) reads and scripts write: yaml.dump's sorted keys and
    block-list origin, a tuple origin (`!!python/tuple`), scenery_builder's extra keys and
    nested metadata, quoted numbers, an exponent, `negate: false` (Nav2), a leading `---`."""
    import yaml

    meta = {"image": "office.pgm", "resolution": 0.05, "origin": [-1.0, -0.5, 0.0],
            "negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196}
    variants = {
        "dump": yaml.dump(meta),
        "safe_dump": yaml.safe_dump(meta, sort_keys=False),
        "tuple": yaml.dump({**meta, "origin": (-1.0, -0.5, 0.0)}),
        "generated": "attributed_to: https://purl.org/secorolab/scenery_builder\n"
        "derived_from:\n- ../json-ld/floorplan.fpm.json\n"
        + yaml.dump({**meta, "metadata": {"updated_at": "2026-07-27T14:23:13"}}),
        "strings": "---\nimage: 'office.pgm'\nresolution: \"5e-2\"\norigin: [-1, -.5, 0]\n"
        "negate: false\noccupied_thresh: +0.65\nfree_thresh: 0.196  # map_saver's\n",
    }
    assert "origin:\n- -1.0" in variants["dump"]  # what the block-list case is about
    assert "!!python/tuple" in variants["tuple"]
    for name, text in variants.items():
        y = tmp_path / f"{name}.yaml"
        y.write_text(text)
        (tmp_path / "office.pgm").write_bytes((MAPS / "office.pgm").read_bytes())
        _same_map_as_office(y)
        got, want = load_scenario(y), load_scenario(MAPS / "office.yaml")
        assert got.start_pose == want.start_pose and got.bounds_m == want.bounds_m, name
        assert len(got.walls) == len(want.walls), name
        assert all(np.array_equal(a, b) for a, b in zip(got.walls, want.walls, strict=True))
    assert parse_map_yaml(tmp_path / "strings.yaml")["negate"] == 0
    (tmp_path / "t.yaml").write_text(variants["safe_dump"].replace("negate: 0", "negate: true"))
    assert parse_map_yaml(tmp_path / "t.yaml")["negate"] == 1


@pytest.mark.parametrize(
    "old, new, fragments",
    [
        ("negate: 0", "negat: 1", ("negat", "did you mean negate")),
        ("origin: [-1.0, -0.5, 0.0]", "orgin: [-1.0, -0.5, 0.0]", ("orgin", "did you mean origin")),
        ("mode: trinary", "mode: trinary\nmode: scale", ("mode", "given twice (lines 8 and 9)")),
        ("resolution: 0.05", "resolution: nan", ("resolution", "expected a number")),
        ("resolution: 0.05", "resolution: 1_0", ("resolution", "expected a number")),
        ("resolution: 0.05", "resolution: [0.05]", ("resolution", "single value")),
        ("origin: [-1.0, -0.5, 0.0]", "origin: [-1.0, -0.5, zero]", ("origin", "number")),
        ("origin: [-1.0, -0.5, 0.0]", "origin: {x: 1}", ("origin", "expected [x, y, yaw]")),
        ("negate: 0", "negate: yes please", ("negate", "expected 0 or 1")),
        ("negate: 0", "negate: [0", ("line 6", "not valid YAML", "from line 5")),
        ("free_thresh: 0.196", "\tfree_thresh: 0.196", ("not valid YAML",)),
    ],
)
def test_bad_map_yaml_spellings_are_one_line(tmp_path, old, new, fragments):
    text = (MAPS / "office.yaml").read_text()
    assert old in text
    _rejects(_copy_map(tmp_path, text.replace(old, new)), *fragments)


def test_a_map_yaml_that_is_not_a_mapping_is_one_line(tmp_path):
    _rejects(_copy_map(tmp_path, "- image: office.pgm\n"), "expected 'key: value' lines")


def test_a_wrong_suffix_is_rejected(tmp_path):
    _rejects(_write(tmp_path, GOOD, "w.json"), ".toml")


# --------------------------------------------------------------------------- the key reference


def test_the_readme_lists_every_scenario_key_as_the_code_does():
    from carexplore.sim.scenario import scenario_keys_reference

    text = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    start, end = "<!-- scenario-keys:start -->\n", "\n<!-- scenario-keys:end -->"
    assert start in text and end in text
    readme = text[text.index(start) + len(start): text.index(end)]
    assert readme == scenario_keys_reference(), (
        "README.md's scenario-keys table is out of date: replace it with the output of "
        "python -c 'from carexplore.sim.scenario import scenario_keys_reference as r; print(r())'")


def test_the_reference_covers_every_field_and_the_loader_accepts_every_key(tmp_path):
    """Each section key of the reference is accepted by the loader (its default written back
    loads to the dataclass default), and every dataclass field appears once."""
    import dataclasses

    from carexplore.config import SECTIONS
    from carexplore.sim.scenario import scenario_key_rows

    rows = scenario_key_rows()
    for section, cls in SECTIONS.items():
        keys = [r[1] for r in rows if r[0] == section]
        assert len(keys) == len(dataclasses.fields(cls)) == len(set(keys))
        body = "\n".join(f"{r[1]} = {r[4]}" for r in rows if r[0] == section)
        sc = load_scenario(_write(tmp_path, GOOD.replace("[robot]\nmax_steer_deg = 20.0\n", "")
                                  .replace("[sensor]\nfov_deg = 180.0\nrange_m = 4.0\n", "")
                                  + f"[{section}]\n{body}\n", f"{section}.toml"))
        for f in dataclasses.fields(cls):
            got, want = getattr(getattr(sc, section), f.name), getattr(cls(), f.name)
            if isinstance(want, str):
                assert got == want, (section, f.name)
            else:  # the table shows 6 significant digits
                assert got == pytest.approx(want, rel=1e-5), (section, f.name)


# ------------------------------------------------------------------ checks needing the world

L_ROOM = """\
[world]
bounds_m = {bounds}
{extra}
[[world.walls]]
polyline = [[0.0, 0.0], [8.0, 0.0], [8.0, 4.0], [4.0, 4.0], [4.0, 8.0], [0.0, 8.0], [0.0, 0.0]]
[start]
x = {x}
y = {y}
"""


def _l_room(tmp_path, bounds="[-0.5, -0.5, 8.5, 8.5]", x=1.0, y=1.0, extra=""):
    return _write(tmp_path, L_ROOM.format(bounds=bounds, x=x, y=y, extra=extra))


def test_an_l_room_inside_its_bounds_loads(tmp_path):
    sc = load_scenario(_l_room(tmp_path))
    assert sc.open_world is False and sc.bounds_m == (-0.5, -0.5, 8.5, 8.5)


def test_a_wall_outside_the_bounds_is_named(tmp_path):
    msg = _rejects(_l_room(tmp_path, bounds="[-0.5, -0.5, 4.0, 4.0]"),
                   "world.walls[0]:", "(8, 0) lies outside world.bounds_m")
    assert "widen bounds_m to [-0.5, -0.5, 8, 8]" in msg
    box = "[[world.boxes]]\ncenter = [8.3, 2.0]\nsize = [1.0, 1.0]\n"
    _rejects(_write(tmp_path, L_ROOM.format(bounds="[-0.5, -0.5, 8.5, 8.5]", x=1.0, y=1.0,
                                            extra="") + box), "world.boxes[0]:", "outside")


def test_a_start_outside_the_walls_is_rejected_unless_the_world_is_open(tmp_path):
    # The missing quadrant of the L: inside the bounds, clear of every wall, but not enclosed.
    _rejects(_l_room(tmp_path, x=6.0, y=6.0), "start:", "do not enclose", "open = true")
    sc = load_scenario(_l_room(tmp_path, x=6.0, y=6.0, extra="open = true"))
    assert sc.open_world is True
    _rejects(_l_room(tmp_path, extra="open = 1"), "world.open", "expected true or false")


def test_a_room_with_a_gap_to_the_edge_is_open(tmp_path):
    gap = GOOD.replace("[5.0, 4.0], [0.0, 4.0], [0.0, 0.0]]", "[5.0, 4.0], [0.0, 4.0], [0.0, 2.5]]")
    assert gap != GOOD
    _rejects(_write(tmp_path, gap), "start:", "reaches the edge of world.bounds_m")
    load_scenario(_write(tmp_path, gap.replace("[world]\n", "[world]\nopen = true\n")))


def test_a_scenario_built_in_code_is_checked_too():
    from carexplore.config import PlannerConfig, Scenario
    from carexplore.errors import ConfigError
    from carexplore.sim.scenario import check_world

    base = dict(name="t", source=Path("t.toml"), bounds_m=(0.0, 0.0, 4.0, 4.0),
                walls=(np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0], [0.0, 0.0]]),),
                start_pose=(1.0, 1.0, 0.0))
    check_world(Scenario(**base))
    for kwargs, key in [
        ({"duration_s": -1.0}, "duration_s"),
        ({"seed": -2}, "seed"),
        ({"bounds_m": (0.0, 0.0, -1.0, 4.0)}, "world.bounds_m"),
        ({"planner": "fast"}, "planner"),
    ]:
        with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
            Scenario(**{**base, **kwargs})
    for build, key in [
        (lambda: PlannerConfig(node_limit=1), "planner.node_limit: 1 must be >= 2"),
        (lambda: PlannerConfig(node_limit=2.5), "planner.node_limit: expected int"),
        (lambda: RobotConfig(length_m=0.3), "robot.length_m"),
        (lambda: MapConfig(p_free=0.4, p_occupied=0.35), "map.p_occupied"),
        (lambda: SensorConfig(range_m=float("nan")), "sensor.range_m: expected a finite"),
        (lambda: MIConfig(method="fastest"), "mi.method"),
    ]:
        with pytest.raises(ConfigError) as info:
            build()
        assert key in str(info.value)
    outside = Scenario(**{**base, "bounds_m": (0.0, 0.0, 3.0, 4.0)})
    with pytest.raises(ScenarioError, match=r"t\.toml: walls\[0\]: the point \(4, 0\)"):
        check_world(outside)


def test_a_bare_map_yaml_is_a_car_world_with_the_area_budget():
    from carexplore.sim.scenario import CAR_LIDAR_NOISE_STD_M, CAR_LOGODDS_MIN, reachable_area_m2

    sc = load_scenario(MAPS / "office.yaml")
    assert sc.robot.kind == "car"
    assert sc.sensor.noise_std_m == CAR_LIDAR_NOISE_STD_M == 0.03
    assert sc.map.logodds_min == CAR_LOGODDS_MIN == -12.0
    area = reachable_area_m2(sc)
    assert 10.0 < area < (sc.bounds_m[2] - sc.bounds_m[0]) * (sc.bounds_m[3] - sc.bounds_m[1])
    assert sc.duration_s == pytest.approx(max(180.0, 0.7 * area), abs=0.05)


# --------------------------------------------------------------------------- --set


def test_settings_apply_as_file_keys_do():
    """`with_settings`: each SECTION.KEY=VALUE gives what the same key in the file gives
    (TOML values, degrees to radians), the later of two wins, the scenario given is unchanged,
    and every other field keeps its value."""
    from carexplore.sim.scenario import with_settings

    lab = load_scenario("lab")
    got = with_settings(lab, [
        "planner.goal_route_scans = 8", "robot.max_steer_deg=15", "sensor.noise_std_m=0.01",
        "planner.plan_ahead=true", "sensor.noise_std_m=0.02",
    ])
    assert got.planner.goal_route_scans == 8 and got.planner.plan_ahead is True
    assert got.robot.max_steer_rad == pytest.approx(math.radians(15.0))
    assert got.sensor.noise_std_m == 0.02
    assert lab.planner.goal_route_scans == 0 and lab.sensor.noise_std_m == 0.03
    same = dataclasses.replace(
        got, planner=lab.planner, robot=lab.robot, sensor=lab.sensor)
    assert same == lab
    assert with_settings(lab, []) is lab


@pytest.mark.parametrize("item, words", [
    ("planner.goal_route_scans=-1", "planner.goal_route_scans: -1 must be >= 0"),
    ("planner.nope=1", "planner.nope: unknown key"),
    ("plan.node_limit=1", "SECTION one of robot, sensor, map, planner, mi"),
    ("duration_s=10", "SECTION one of"),
    ("planner.node_limit=abc", "is not a TOML value"),
    ("planner.node_limit", "expected SECTION.KEY=VALUE"),
    ("robot.max_steer_rad=0.3", "use max_steer_deg"),
    ("planner.min_path_m=true", "expected a number"),
    ("robot.length_m=0.3", "robot.length_m"),
])
def test_a_bad_setting_is_one_line_naming_it(item, words):
    from carexplore.sim.scenario import with_settings

    with pytest.raises(ScenarioError) as e:
        with_settings(load_scenario("lab"), [item])
    assert words in str(e.value) and "\n" not in str(e.value)
