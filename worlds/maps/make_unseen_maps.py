"""Writes the test maps that are *not* shipped worlds (the README's "Maps not in the repository";
their per-map tables are in docs/exploration-log.md): `uv run python
worlds/maps/make_unseen_maps.py OUT_DIR`, then e.g. `uv run run.py OUT_DIR/hall28.yaml --method
approx-fsmi,frontier --no-record`.
With `--held-out` it writes five other maps instead (`held_out`: five of these layouts at other
rotations and noise seeds), for checks on maps that no setting was chosen on; with `--families`,
five maps of layout families the others do not have (`families`, the second table); with
`--fresh`, five more new layouts (`fresh`, the third table); with `--slam`, five maps made the
way a SLAM run makes them (`slam`, the fourth table); with `--blind`, five more layouts made
after all of those had been run (`blind`, the fifth table).

Nothing in `worlds/` or the tests uses them: they stand for the real ROS map_server maps the
project is tried on. Like `make_slam_map.py`: 0.05 m pixels, map_server's trinary convention,
a plan rotated by a few degrees (staircase walls), wall faces jittered by up to 3 pixels,
obstacles seen only from outside (a 2-pixel occupied rim, 15% of it missing, around an unknown
interior). "specks": 0.2% of the free pixels turned unknown (`sim.rosmap.unobserved_floor` takes
most of them as floor). Seeded: the same pixels every run.

The two tight starts of the table are TOMLs beside the maps, with `[robot] kind = "car"`,
`[sensor] noise_std_m = 0.03`, `[map] logodds_min = -12.0` and the area budget
(`sim.scenario.area_budget_s`): `office6_clean.yaml` with `[start] x = 1.40, y = 2.5,
yaw_deg = 0` (0.3 m from the desk, facing it), and `worlds/maps/slam_room.yaml` with
`x = 3.96, y = 2.0, yaw_deg = 0` (0.3 m from a pillar).

| file | what |
| --- | --- |
| hall20 | a 20 m x 12 m hall, two partitions, six pillars, three shelves; specks |
| apt12, apt12_clean | a 12 m x 9 m apartment rotated 7 deg: four rooms off a hall, 1.2 m doors |
| hall28, hall28_clean | a 28 m x 14 m hall rotated 3 deg: nine shelf rows, four pillars, a bay |
| office6, office6_clean | a 6 m x 5 m office with a desk island and a post |
| floor16, floor16_specks | a 16 m x 10 m office floor rotated 2 deg: a 1.5 m corridor, six rooms |
|  | with 0.8 m doors (about 0.7 m after the jitter), desks, a 0.2 m post |
| floor16_canvas | floor16 on a 100 m x 100 m unknown canvas, as a SLAM package saves it |
| lab10 | a cluttered 10 m x 8 m lab rotated 4 deg: a table and a bench with unknown interiors, |
|  | eight chairs (10 cm legs 0.45 m apart), a walker's occupied dots |
| ring30 | a 30 m x 12 m building rotated 1.5 deg: a 1.75 m corridor all round a core of four |
|  | rooms, each with one 0.9 m door (two off the bottom corridor, two off the top) and a table |

`--families` (`families`; made after 7841eab, no setting chosen on them before it):

| file | what |
| --- | --- |
| maze20 | a 20 m x 14 m grid of 1.2 m corridors (0.9-1.2 m after the jitter) round eight solid |
|  | blocks, rotated 2.5 deg, two dead ends, a 0.3 m post in one junction; specks |
| maze20w | the same grid with 1.5 m corridors and no post |
| wing16 | an 8 m square room, a round room (3 m radius) off it through a 1 m door and a 3.2 m |
|  | wide wing at 45 deg; a round table, a round pillar, a box |
| cafe14 | a 14 m x 10 m open plan rotated -3 deg: eleven tables, a counter, 25 chairs' legs |
| fan8 | an 8 m x 6 m room whose 1 m door opens onto space the SLAM run never entered: the rays |
|  | through it left a fan of free pixels (1-pixel lines at its far end) in the unknown |

`--fresh` (`fresh`; made after 5759151 and run once there, no setting chosen on them):

| file | what |
| --- | --- |
| house14 | an L-shaped house rotated 6 deg: three rooms in a 14 m x 6 m wing, 0.9 m doors, a |
|  | 6 m x 5 m wing above through a 0.9 m door; beds, a table, round tables; specks |
| hall25 | a 25 m x 12 m hall rotated -4 deg: eight pillars in two rows, four shelves at 30 deg |
| school18 | an 18 m x 10 m floor rotated 3 deg: a 2 m corridor, three classrooms each side |
|  | through 1 m doors, desks in rows; specks |
| open12 | a pentagonal room 12 m across rotated 10 deg: five round tables, a box |
| clinic10 | a 10 m x 8 m clinic rotated -6 deg: a 2 m hall, four 2.5 m rooms each side through |
|  | 0.8 m doors, a bed and a cabinet in each; specks |

`--slam` (`slam`; made after f97cce8, no setting chosen on them): not rendered plans but what a
mapping robot's scans saw (`_slam_render`: a 360 deg, 8 m lidar every 0.2 m along a route, range
noise, a drifting pose estimate, map_server's thresholds). Floor in the shadow of furniture and
of door frames stays unknown, as do the parts of rooms the route only looked into; walls are as
thick as the drift smears them; free pixels may meet unknown ones with no wall pixel between.

| file | what |
| --- | --- |
| school18_slam | the school floor rotated -2 deg; the route enters two of the six classrooms |
| clinic10_slam | the clinic rotated 4 deg; the route enters two of the eight rooms |
| house14_slam | the house rotated -3 deg; the route goes through the three rooms of the long wing |
|  | and looks into the wing above from its door |
| hall25_slam | the hall with slanted shelves rotated 2 deg; a route along the middle and the top |
| apt12_slam | the apartment rotated -5 deg; the route enters two rooms and looks into the third |

`--blind` (`blind`; made after aaca15c and run once there, no setting chosen on them):

| file | what |
| --- | --- |
| library16 | a 16 m x 11 m reading room rotated 5 deg: six 4 m shelf rows, 1.4 m aisles, round |
|  | tables, a desk; two study rooms off its side through 0.9 m doors; specks |
| dorm20_slam | a 20 m x 8 m dormitory floor rotated -2.5 deg, scanned: a 1.8 m corridor, five |
|  | rooms each side through 0.9 m doors (a bed and a desk in each), a stair hall at its end; |
|  | the route enters two rooms |
| garage22 | a 22 m x 14 m parking garage rotated 1 deg: twelve 0.5 m pillars, six parked cars, a |
|  | ramp wall, a stair core cut from one corner |
| flat9 | a 9 m x 7 m flat rotated -8 deg: a living room, a kitchen with an island through a |
|  | 1.2 m opening, a bedroom through a 0.8 m door whose bed stands 0.35 m inside it (no car |
|  | passes: the bedroom and its bathroom are seen only through the door); specks |
| lobby26_slam | a 26 m x 16 m lobby rotated 0.5 deg, scanned: a hall with sofa groups, a round |
|  | atrium that opens into an annex (also a 1.2 m door from the hall), two offices |
"""

import sys
from pathlib import Path

import numpy as np
from scipy import ndimage

from carexplore.sim.rosmap import write_ros_map

RES = 0.05  # [m] per pixel
FREE, OCC, UNK = 254, 0, 205
SPECKS = 0.002  # fraction of the free pixels turned unknown


def _write(out: Path, name: str, img: np.ndarray, origin: tuple[float, float]) -> None:
    """`img` (ny, nx) with row iy along +y."""
    write_ros_map(out, name, img, RES, origin, "a test map, not a shipped world",
                  "worlds/maps/make_unseen_maps.py")


def hall20(out: Path) -> None:
    rng = np.random.default_rng(3)
    w, h = 420, 260
    img = np.full((h, w), UNK, np.uint8)
    x = (np.arange(w) + 0.5) * RES - 0.5
    y = (np.arange(h) + 0.5) * RES - 0.5
    X, Y = np.meshgrid(x, y)
    room = (X > 0) & (X < 20) & (Y > 0) & (Y < 12)
    room &= ~((X > 8) & (X < 8.2) & (Y > 0) & (Y < 8))  # a partition, a 4 m opening at the top
    room &= ~((X > 14) & (X < 14.2) & (Y > 4) & (Y < 12))  # another, open at the bottom
    dist = ndimage.distance_transform_edt(room)
    jit = ndimage.uniform_filter(rng.random((h, w)), size=5) * 3.0
    free = room & (dist > jit)
    solid = np.zeros_like(room)
    for cx, cy in [(3, 3), (3, 9), (11, 3), (11, 8), (17, 2), (17, 7)]:
        solid |= (X - cx) ** 2 + (Y - cy) ** 2 < 0.35**2  # pillars
    for x0, y0, bw, bh in [(4.5, 5.5, 2.0, 0.6), (15.5, 9.5, 2.5, 0.6), (9.5, 10.0, 2.0, 0.5)]:
        solid |= (X > x0) & (X < x0 + bw) & (Y > y0) & (Y < y0 + bh)  # shelves
    rim = ndimage.binary_dilation(solid, iterations=2) & ~solid
    free &= ~solid & ~rim
    img[free] = FREE
    wall = ndimage.binary_dilation(free, iterations=2) & ~free
    img[wall & ~solid] = OCC
    img[rim & (rng.random((h, w)) > 0.15)] = OCC  # broken rims
    img[solid] = UNK
    img[free & (rng.random((h, w)) < SPECKS)] = UNK
    _write(out, "hall20", img, (-0.5, -0.5))


def _plan_grid(size_m, rot_deg):
    """(h, w, U, V): an image with a 1 m margin round a `size_m` plan (origin (-1, -1)) and the
    plan coordinates [m] of its pixel centres, the plan turned by `rot_deg` about its centre."""
    w, h = int(size_m[0] / RES) + 40, int(size_m[1] / RES) + 40
    X, Y = np.meshgrid((np.arange(w) + 0.5) * RES - 1.0, (np.arange(h) + 0.5) * RES - 1.0)
    c = np.radians(rot_deg)
    cx, cy = size_m[0] / 2, size_m[1] / 2
    U = (X - cx) * np.cos(c) + (Y - cy) * np.sin(c) + cx
    V = -(X - cx) * np.sin(c) + (Y - cy) * np.cos(c) + cy
    return h, w, U, V


def _render(out, name, size_m, solid_fn, rooms_fn, rot_deg, seed, speck, marks_fn=None):
    """`marks_fn`: occupied marks in free space (chair legs, a walker's dots), drawn last."""
    rng = np.random.default_rng(seed)
    h, w, U, V = _plan_grid(size_m, rot_deg)
    room = rooms_fn(U, V)
    solid = solid_fn(U, V)
    dist = ndimage.distance_transform_edt(room)
    jit = ndimage.uniform_filter(rng.random((h, w)), size=5) * 3.0
    free = room & (dist > jit) & ~solid
    rim = ndimage.binary_dilation(solid, iterations=2) & ~solid & room
    free &= ~rim
    marks = np.zeros_like(free) if marks_fn is None else marks_fn(U, V)
    free &= ~marks
    img = np.full((h, w), UNK, np.uint8)
    img[free] = FREE
    wall = ndimage.binary_dilation(free, iterations=2) & ~free
    img[wall] = OCC
    img[rim & (rng.random((h, w)) > 0.15)] = OCC
    img[solid] = UNK
    img[free & (rng.random((h, w)) < speck)] = UNK
    img[marks] = OCC
    _write(out, name, img, (-1.0, -1.0))
    return img


# [px] a SLAM package's whole canvas, the building in one part of it (gmapping's default is
# 4000 x 4000; `sim.rosmap.crop_to_floor` crops it)
CANVAS_PX = 2000
CANVAS_AT_PX = (880, 820)  # (row, column) of the map's lower-left pixel on the canvas


def canvas(out: Path, name: str, img: np.ndarray) -> None:
    """`img` (a map written with origin (-1, -1)) on a CANVAS_PX-square unknown canvas, at the
    same world position."""
    big = np.full((CANVAS_PX, CANVAS_PX), UNK, np.uint8)
    r, c = CANVAS_AT_PX
    big[r : r + img.shape[0], c : c + img.shape[1]] = img
    _write(out, name, big, (-1.0 - c * RES, -1.0 - r * RES))


def _box(U, V, x0, y0, x1, y1):
    return (U > x0) & (U < x1) & (V > y0) & (V < y1)


def _apt_rooms(U, V):
    r = _box(U, V, 0, 0, 12, 9)
    for wl in [_box(U, V, 0, 3.9, 4.0, 4.1), _box(U, V, 5.2, 3.9, 12, 4.1),  # hall wall, door
               _box(U, V, 5.9, 0, 6.1, 2.0), _box(U, V, 5.9, 3.2, 6.1, 4.1),
               _box(U, V, 6.9, 4.0, 7.1, 6.0), _box(U, V, 6.9, 7.2, 7.1, 9)]:
        r &= ~wl
    return r


def _apt_solid(U, V):
    s = _box(U, V, 1.0, 0.8, 2.6, 1.6) | _box(U, V, 9.0, 1.0, 10.5, 2.2)
    s |= _box(U, V, 2.0, 6.5, 3.5, 7.5)
    s |= (U - 9.5) ** 2 + (V - 7.0) ** 2 < 0.3**2
    return s


def _hall_rooms(U, V):
    return _box(U, V, 0, 0, 28, 14) & ~_box(U, V, 22, 10, 28, 14) | _box(U, V, 22, 10, 24.5, 14)


def _hall_solid(U, V):
    s = np.zeros_like(U, dtype=bool)
    for x0 in (3.0, 10.0, 17.0):
        for y0 in (2.0, 4.4, 6.8):
            s |= _box(U, V, x0, y0, x0 + 5.0, y0 + 0.7)
    for px in (4.0, 9.0, 14.0, 19.0):
        s |= (U - px) ** 2 + (V - 11.0) ** 2 < 0.25**2
    return s


def _off_rooms(U, V):
    return _box(U, V, 0, 0, 6, 5)


def _off_solid(U, V):
    return _box(U, V, 2.2, 2.0, 3.8, 3.0) | ((U - 1.0) ** 2 + (V - 4.0) ** 2 < 0.2**2)


def _floor_rooms(U, V):
    r = _box(U, V, 0, 0, 16, 10)
    walls = [_box(U, V, 0, 4.15, 16, 4.25), _box(U, V, 0, 5.75, 16, 5.85)]  # corridor
    for x in (5.3, 10.6):
        walls += [_box(U, V, x - 0.05, 0, x + 0.05, 4.25), _box(U, V, x - 0.05, 5.75, x + 0.05, 10)]
    for wl in walls:
        r &= ~wl
    for x0 in (1.5, 7.0, 12.3):  # 0.8 m doors, bottom and top rooms
        r |= _box(U, V, x0, 4.1, x0 + 0.8, 4.3) | _box(U, V, x0 + 1.0, 5.7, x0 + 1.8, 5.9)
    return r & _box(U, V, 0, 0, 16, 10)


def _floor_solid(U, V):
    s = np.zeros_like(U, dtype=bool)
    for x0 in (0.8, 6.2, 11.5):
        s |= _box(U, V, x0, 1.0, x0 + 1.6, 1.8) | _box(U, V, x0 + 1.8, 7.6, x0 + 3.2, 8.4)
    s |= (U - 8.0) ** 2 + (V - 4.5) ** 2 < 0.1**2  # a 0.2 m post 0.25 m off the corridor wall
    return s


def _lab_rooms(U, V):
    return _box(U, V, 0, 0, 10, 8)


def _lab_solid(U, V):
    return _box(U, V, 3.5, 3.2, 6.5, 4.6) | _box(U, V, 0.0, 6.9, 4.0, 8.0)  # table, bench


def _lab_marks(U, V):
    """lab10's occupied marks in free space: eight chairs whose legs are 10 cm blobs 0.45 m
    apart (too close for the car to pass between), and the dots a person walking through the
    scan leaves in a SLAM map (posts to the simulator)."""
    marks = np.zeros(U.shape, dtype=bool)
    for cx, cy in [(3.0, 2.6), (4.6, 2.5), (6.2, 2.6), (7.1, 3.9), (5.4, 5.2), (3.8, 5.2),
                   (8.6, 1.0), (1.0, 1.2)]:
        for dx in (-0.225, 0.225):
            for dy in (-0.225, 0.225):
                marks |= _box(U, V, cx + dx - 0.05, cy + dy - 0.05, cx + dx + 0.05, cy + dy + 0.05)
    for t in np.linspace(0.0, 1.0, 9):  # a walker's dots across the room, every ~0.9 m
        px, py = 1.5 + 7.0 * t, 6.2 - 4.5 * t
        marks |= (U - px) ** 2 + (V - py) ** 2 < 0.06**2
    return marks


def _ring_rooms(U, V):
    r = _box(U, V, 0, 0, 30, 12)
    core = [_box(U, V, 1.75, 1.75, 28.25, 1.85), _box(U, V, 1.75, 10.15, 28.25, 10.25),
            _box(U, V, 1.75, 1.75, 1.85, 10.25), _box(U, V, 28.15, 1.75, 28.25, 10.25)]
    core += [_box(U, V, x - 0.05, 1.75, x + 0.05, 10.25) for x in (8.4, 15.0, 21.6)]
    for wl in core:
        r &= ~wl
    for x0 in (4.0, 11.0, 17.5, 24.5):  # one 0.9 m door from the ring into each room
        y0 = 1.7 if x0 < 15 else 10.1
        r |= _box(U, V, x0, y0, x0 + 0.9, y0 + 0.2)
    return r & _box(U, V, 0, 0, 30, 12)


def _ring_solid(U, V):
    s = np.zeros_like(U, dtype=bool)
    for x0 in (3.0, 9.5, 16.2, 22.8):
        s |= _box(U, V, x0, 5.2, x0 + 2.8, 6.6)  # a table in each room
    return s


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    hall20(out)
    _render(out, "lab10", (10, 8), _lab_solid, _lab_rooms, 4.0, 31, 0.0, _lab_marks)
    _render(out, "ring30", (30, 12), _ring_solid, _ring_rooms, 1.5, 41, 0.0)
    for speck, suffix in ((SPECKS, ""), (0.0, "_clean")):
        _render(out, f"apt12{suffix}", (12, 9), _apt_solid, _apt_rooms, 7.0, 11, speck)
        _render(out, f"hall28{suffix}", (28, 14), _hall_solid, _hall_rooms, 3.0, 12, speck)
        _render(out, f"office6{suffix}", (6, 5), _off_solid, _off_rooms, 0.0, 13, speck)
    for speck, suffix in ((0.0, ""), (SPECKS, "_specks")):
        img = _render(out, f"floor16{suffix}", (16, 10), _floor_solid, _floor_rooms, 2.0, 21, speck)
        if not speck:
            canvas(out, "floor16_canvas", img)
    print(f"wrote {len(list(out.glob('*.yaml')))} maps to {out}")


def held_out(out: Path) -> None:
    """Five of the layouts above at other rotations and noise seeds, never used to choose a
    setting (the held-out table of docs/exploration-log.md): new staircases, jitter, rim gaps
    and specks on known plans. Each rotation keeps the rotated plan, walls included, inside its
    image."""
    out.mkdir(parents=True, exist_ok=True)
    _render(out, "apt12_r8", (12, 9), _apt_solid, _apt_rooms, -8.0, 101, SPECKS)
    _render(out, "hall28_r2", (28, 14), _hall_solid, _hall_rooms, -2.0, 102, 0.0)
    _render(out, "floor16_r5", (16, 10), _floor_solid, _floor_rooms, -5.0, 103, 0.0)
    _render(out, "lab10_r11", (10, 8), _lab_solid, _lab_rooms, 11.0, 104, 0.0, _lab_marks)
    _render(out, "office6_r15", (6, 5), _off_solid, _off_rooms, 15.0, 105, SPECKS)
    print(f"wrote {len(list(out.glob('*.yaml')))} maps to {out}")


def _grid_rooms(U, V, blocks, stubs):
    r = _box(U, V, 0, 0, 20, 14)
    for b in (*blocks, *stubs):
        r &= ~_box(U, V, *b)
    return r


def _maze_rooms(U, V):
    """A corridor grid: eight solid blocks between 1.2 m corridors, two stubs closed off."""
    blocks = [(1.2, 1.2, 6.0, 4.0), (7.2, 1.2, 12.0, 4.0), (13.2, 1.2, 18.8, 4.0),
              (1.2, 5.2, 4.0, 8.8), (5.2, 5.2, 12.0, 8.8), (13.2, 5.2, 18.8, 8.8),
              (1.2, 10.0, 9.0, 12.8), (10.2, 10.0, 18.8, 12.8)]
    return _grid_rooms(U, V, blocks, [(18.8, 4.0, 20, 5.2), (0, 8.8, 1.2, 10.0)])


def _maze_wide_rooms(U, V):
    """The same grid with 1.5 m corridors."""
    blocks = [(1.5, 1.5, 5.85, 3.85), (7.35, 1.5, 11.85, 3.85), (13.35, 1.5, 18.5, 3.85),
              (1.5, 5.35, 3.85, 8.65), (5.35, 5.35, 11.85, 8.65), (13.35, 5.35, 18.5, 8.65),
              (1.5, 10.15, 8.85, 12.5), (10.35, 10.15, 18.5, 12.5)]
    return _grid_rooms(U, V, blocks, [(18.5, 3.85, 20, 5.35), (0, 8.65, 1.5, 10.15)])


def _maze_solid(U, V):
    return (U - 12.6) ** 2 + (V - 9.4) ** 2 < 0.15**2  # a post in a junction


def _no_solid(U, V):
    return np.zeros(U.shape, dtype=bool)


def _wing_rooms(U, V):
    main = _box(U, V, 0, 0, 8, 8)
    c = np.cos(np.pi / 4)  # a wing at 45 deg from the main room's top-right corner
    a, b = c * ((U - 8) + (V - 8)), c * ((V - 8) - (U - 8))
    wing = (a > -1.5) & (a < 7.0) & (b > -1.6) & (b < 1.6)
    rnd = (U - 3.5) ** 2 + (V - 12.0) ** 2 < 3.0**2  # a round room above the main one
    door = _box(U, V, 3.0, 7.8, 4.0, 9.2)
    return main | wing | rnd | door


def _wing_solid(U, V):
    s = (U - 4) ** 2 + (V - 4) ** 2 < 1.0**2  # a round table
    s |= (U - 3.5) ** 2 + (V - 12.0) ** 2 < 0.5**2  # a pillar in the round room
    s |= _box(U, V, 0.6, 0.6, 2.0, 1.4)
    return s


def _cafe_rooms(U, V):
    return _box(U, V, 0, 0, 14, 10)


def _cafe_solid(U, V):
    rng = np.random.default_rng(7)
    s = np.zeros(U.shape, dtype=bool)
    for i in range(4):
        for j in range(3):
            cx = 2.0 + 3.3 * i + rng.uniform(-0.3, 0.3)
            cy = 2.0 + 3.0 * j + rng.uniform(-0.3, 0.3)
            if (i, j) != (0, 0):
                s |= _box(U, V, cx - 0.5, cy - 0.4, cx + 0.5, cy + 0.4)  # tables
    s |= _box(U, V, 12.0, 0.0, 14.0, 3.0)  # a counter in a corner
    return s


def _cafe_marks(U, V):
    rng = np.random.default_rng(8)
    m = np.zeros(U.shape, dtype=bool)
    for _ in range(25):  # chairs' legs, 8 cm dots 0.4 m apart
        cx, cy = rng.uniform(0.5, 11.5), rng.uniform(0.5, 9.5)
        for dx in (-0.2, 0.2):
            for dy in (-0.2, 0.2):
                m |= (U - cx - dx) ** 2 + (V - cy - dy) ** 2 < 0.04**2
    return m


def fan8(out: Path) -> None:
    """An 8 m x 6 m room whose 1 m door opens onto space the SLAM run never entered: 60 rays
    from inside the room through the door left free pixels beyond it, a solid wedge near the
    door and 1-pixel lines at its far end, in the unknown."""
    rng = np.random.default_rng(9)
    w, h = int(16 / RES), int(8 / RES)
    x = (np.arange(w) + 0.5) * RES - 1.0
    y = (np.arange(h) + 0.5) * RES - 1.0
    X, Y = np.meshgrid(x, y)
    room = _box(X, Y, 0, 0, 8, 6) | _box(X, Y, 7.9, 2.5, 8.3, 3.5)
    dist = ndimage.distance_transform_edt(room)
    jit = ndimage.uniform_filter(rng.random((h, w)), size=5) * 3.0
    free = room & (dist > jit)
    solid = _box(X, Y, 3, 2, 5, 3.5)
    rim = ndimage.binary_dilation(solid, iterations=2) & ~solid
    free &= ~solid & ~rim
    rays = np.zeros_like(free)
    for ang in np.radians(np.linspace(-12, 12, 60)):
        for r in np.arange(3.3, 10.0, RES / 2):
            ix = int((5.0 + r * np.cos(ang) + 1.0) / RES)
            iy = int((3.0 + r * np.sin(ang) + 1.0) / RES)
            if 0 <= ix < w and 0 <= iy < h:
                rays[iy, ix] = True
    free |= rays & (X > 8.2)
    img = np.full((h, w), UNK, np.uint8)
    img[free] = FREE
    img[ndimage.binary_dilation(free, iterations=2) & ~free & ~(X > 8.25)] = OCC
    img[rim & (rng.random((h, w)) > 0.15)] = OCC
    img[solid] = UNK
    _write(out, "fan8", img, (-1.0, -1.0))


def families(out: Path) -> None:
    """Five maps of layout families the others lack (a corridor grid, non-rectilinear rooms,
    an open plan, a SLAM ray fan), for checks on maps that no setting was chosen on."""
    out.mkdir(parents=True, exist_ok=True)
    _render(out, "maze20", (20, 14), _maze_solid, _maze_rooms, 2.5, 201, SPECKS)
    _render(out, "maze20w", (20, 14), _no_solid, _maze_wide_rooms, 2.5, 201, SPECKS)
    _render(out, "wing16", (16, 16), _wing_solid, _wing_rooms, 0.0, 202, 0.0)
    _render(out, "cafe14", (14, 10), _cafe_solid, _cafe_rooms, -3.0, 203, SPECKS, _cafe_marks)
    fan8(out)
    print(f"wrote {len(list(out.glob('*.yaml')))} maps to {out}")


def _house_rooms(U, V):
    """Three rooms in a 14 m x 6 m wing, a 6 m x 5 m wing above the first two; 0.9 m doors."""
    outline = _box(U, V, 0, 0, 14, 6) | _box(U, V, 0, 5.9, 6, 11)
    r = outline.copy()
    for wl in (_box(U, V, 4.4, 0, 4.6, 6), _box(U, V, 9.4, 0, 9.6, 6), _box(U, V, 0, 5.9, 6, 6.1)):
        r &= ~wl
    r |= _box(U, V, 4.3, 2.0, 4.7, 2.9) | _box(U, V, 9.3, 3.5, 9.7, 4.4)
    r |= _box(U, V, 2.5, 5.8, 3.4, 6.2)
    return r & outline


def _house_solid(U, V):
    s = _box(U, V, 1.0, 1.0, 3.0, 2.0) | _box(U, V, 6.0, 3.5, 8.0, 5.0)
    s |= _box(U, V, 11.0, 0.5, 13.5, 1.3) | _box(U, V, 1.0, 8.5, 2.5, 10.5)
    s |= ((U - 12.0) ** 2 + (V - 4.0) ** 2 < 0.4**2) | ((U - 4.0) ** 2 + (V - 8.5) ** 2 < 0.5**2)
    return s


def _hall25_solid(U, V):
    """Eight 0.6 m pillars in two rows, four 3 m x 0.6 m shelves at 30 deg."""
    s = np.zeros_like(U, dtype=bool)
    for px in (5.0, 10.0, 15.0, 20.0):
        for py in (4.0, 8.0):
            s |= (U - px) ** 2 + (V - py) ** 2 < 0.3**2
    c, sn = np.cos(np.radians(30)), np.sin(np.radians(30))
    for cx, cy in ((3.0, 1.8), (12.5, 2.0), (22.0, 10.0), (7.5, 10.2)):
        a = (U - cx) * c + (V - cy) * sn
        b = -(U - cx) * sn + (V - cy) * c
        s |= (np.abs(a) < 1.5) & (np.abs(b) < 0.3)
    return s


def _school_rooms(U, V):
    """A 2 m corridor along the middle, three classrooms each side through 1 m doors."""
    outline = _box(U, V, 0, 0, 18, 10)
    r = outline & ~_box(U, V, 0, 3.9, 18, 4.0) & ~_box(U, V, 0, 6.0, 18, 6.1)
    for x in (6.0, 12.0):
        r &= ~_box(U, V, x - 0.05, 0, x + 0.05, 4.0) & ~_box(U, V, x - 0.05, 6.0, x + 0.05, 10)
    for x0 in (2.5, 8.5, 14.5):
        r |= _box(U, V, x0, 3.85, x0 + 1.0, 4.05) | _box(U, V, x0 + 0.5, 5.95, x0 + 1.5, 6.15)
    return r & outline


def _school_solid(U, V):
    s = np.zeros_like(U, dtype=bool)
    for x0 in (1.0, 7.0, 13.0):
        s |= _box(U, V, x0, 1.2, x0 + 1.2, 1.8) | _box(U, V, x0 + 2.6, 1.2, x0 + 3.8, 1.8)
        s |= _box(U, V, x0 + 1.0, 8.0, x0 + 3.0, 8.8)
    return s


def _open_rooms(U, V):
    """A regular pentagon with a 6 m circumradius about (6, 6)."""
    sector = np.pi / 5
    a = np.mod(np.arctan2(V - 6.0, U - 6.0) + sector, 2 * sector) - sector
    return np.hypot(U - 6.0, V - 6.0) < 6.0 * np.cos(sector) / np.cos(a)


def _open_solid(U, V):
    s = _box(U, V, 5.5, 1.5, 6.5, 2.5)
    for cx, cy, r in ((4.0, 4.0, 0.5), (8.0, 4.5, 0.5), (6.0, 8.0, 0.6), (3.0, 7.5, 0.3),
                      (9.0, 7.5, 0.3)):
        s |= (U - cx) ** 2 + (V - cy) ** 2 < r**2
    return s


def _clinic_rooms(U, V):
    """A 2 m hall, four 2.5 m rooms each side through 0.8 m doors."""
    outline = _box(U, V, 0, 0, 10, 8)
    r = outline & ~_box(U, V, 0, 2.95, 10, 3.05) & ~_box(U, V, 0, 4.95, 10, 5.05)
    for x in (2.5, 5.0, 7.5):
        r &= ~_box(U, V, x - 0.05, 0, x + 0.05, 3.0) & ~_box(U, V, x - 0.05, 5.0, x + 0.05, 8)
    for x0 in (0.8, 3.3, 5.8, 8.3):
        r |= _box(U, V, x0, 2.9, x0 + 0.8, 3.1) | _box(U, V, x0 + 0.2, 4.9, x0 + 1.0, 5.1)
    return r & outline


def _clinic_solid(U, V):
    s = np.zeros_like(U, dtype=bool)
    for x0 in (0.3, 2.8, 5.3, 7.8):
        s |= _box(U, V, x0, 0.3, x0 + 1.0, 1.2) | _box(U, V, x0 + 0.9, 6.8, x0 + 1.9, 7.7)
    return s


def _one_room(w, h):
    """One open w x h [m] room."""
    return lambda U, V: _box(U, V, 0, 0, w, h)


def fresh(out: Path) -> None:
    """Five more layouts (a house, a hall with slanted shelves, a school floor, a pentagonal
    room, a clinic), made after every setting was chosen: a check on maps none was tuned on."""
    out.mkdir(parents=True, exist_ok=True)
    _render(out, "house14", (14, 11), _house_solid, _house_rooms, 6.0, 201, SPECKS)
    _render(out, "hall25", (25, 12), _hall25_solid, _one_room(25, 12), -4.0, 202, 0.0)
    _render(out, "school18", (18, 10), _school_solid, _school_rooms, 3.0, 203, SPECKS)
    _render(out, "open12", (12, 12), _open_solid, _open_rooms, 10.0, 204, 0.0)
    _render(out, "clinic10", (10, 8), _clinic_solid, _clinic_rooms, -6.0, 205, SPECKS)
    print(f"wrote {len(list(out.glob('*.yaml')))} maps to {out}")


# A SLAM run's map, not a rendered plan: a robot drives `route` (plan coordinates [m]) through
# the true plan with a 360 deg lidar, and the map is what its scans saw. Floor shadowed by
# furniture and the parts of rooms seen only through a door stay unknown, walls are as thick
# as the drift of its pose estimate smears them, and free pixels may meet unknown ones with
# no occupied pixel between (a wall seen at a grazing angle, a room's far end beyond range).
SLAM_RANGE_M = 8.0  # [m] the mapping robot's lidar (an RPLidar-class scanner)
SLAM_BEAMS = 1080  # over 360 deg
SLAM_STEP_M = 0.2  # [m] between scans along the route
SLAM_SIGMA_M = 0.02  # [m] range noise
SLAM_DRIFT_M, SLAM_DRIFT_RAD = 0.04, 0.01  # the pose estimate's largest error
L_FREE, L_OCC = -0.4, 0.9  # log-odds per scan that passes a pixel / ends in it
L_FREE_MAX, L_OCC_MIN = -1.41, 0.62  # map_server's free_thresh 0.196, occupied_thresh 0.65


def _slam_render(out, name, size_m, solid_fn, rooms_fn, rot_deg, seed, route):
    """Writes the map a SLAM run makes of the plan (`rooms_fn` less `solid_fn`, as `_render`
    takes them) driving `route`: a scan every SLAM_STEP_M, each beam cast through the true plan
    and entered at the drifting pose estimate (free along it, occupied at its end), the
    log-odds thresholded as map_server's map_saver does."""
    rng = np.random.default_rng(seed)
    h, w, U, V = _plan_grid(size_m, rot_deg)
    c = np.radians(rot_deg)
    cx, cy = size_m[0] / 2, size_m[1] / 2
    truth = np.pad(~rooms_fn(U, V) | solid_fn(U, V), 1, constant_values=True)
    # the route in world coordinates, a scan every SLAM_STEP_M, heading along it
    r = np.asarray(route, dtype=float)
    seg = np.hypot(*np.diff(r, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    si = np.arange(0.0, s[-1], SLAM_STEP_M)
    u, v = np.interp(si, s, r[:, 0]), np.interp(si, s, r[:, 1])
    px = cx + (u - cx) * np.cos(c) - (v - cy) * np.sin(c)
    py = cy + (u - cx) * np.sin(c) + (v - cy) * np.cos(c)
    ang = np.linspace(0.0, 2 * np.pi, SLAM_BEAMS, endpoint=False)
    steps = np.arange(0.0, SLAM_RANGE_M, RES / 2)
    ray_dx, ray_dy = steps * np.cos(ang[:, None]), steps * np.sin(ang[:, None])  # true beams
    logodds = np.zeros((h, w))
    err = np.zeros(3)  # the pose estimate's error (x, y [m], yaw [rad]): a bounded random walk
    lim = np.array([SLAM_DRIFT_M, SLAM_DRIFT_M, SLAM_DRIFT_RAD])
    for k in range(len(px)):
        err = np.clip(err + rng.normal(0, [0.004, 0.004, 0.001]), -lim, lim)
        ix = np.floor((px[k] + ray_dx + 1.0) / RES).astype(int) + 1
        iy = np.floor((py[k] + ray_dy + 1.0) / RES).astype(int) + 1
        inside = (ix >= 0) & (ix < w + 2) & (iy >= 0) & (iy < h + 2)
        hit = ~inside | truth[np.clip(iy, 0, h + 1), np.clip(ix, 0, w + 1)]
        first = np.where(hit.any(axis=1), hit.argmax(axis=1), len(steps))
        rng_m = steps[np.minimum(first, len(steps) - 1)]  # no hit: the last step
        got = first < len(steps)
        rng_m = rng_m + rng.normal(0, SLAM_SIGMA_M, rng_m.shape) * got
        # inserted at the estimated pose
        ex, ey, eth = px[k] + err[0], py[k] + err[1], ang + err[2]
        ts = steps[None, :]
        fx = np.floor((ex + ts * np.cos(eth)[:, None] + 1.0) / RES).astype(int)
        fy = np.floor((ey + ts * np.sin(eth)[:, None] + 1.0) / RES).astype(int)
        passed = (ts < (rng_m - RES)[:, None]) & (fx >= 0) & (fx < w) & (fy >= 0) & (fy < h)
        free_px = np.unique(fy[passed] * w + fx[passed])
        hx = np.floor((ex + rng_m * np.cos(eth) + 1.0) / RES).astype(int)
        hy = np.floor((ey + rng_m * np.sin(eth) + 1.0) / RES).astype(int)
        ok = got & (hx >= 0) & (hx < w) & (hy >= 0) & (hy < h)
        occ_px = np.unique(hy[ok] * w + hx[ok])
        logodds.ravel()[free_px] += L_FREE
        logodds.ravel()[occ_px] += L_OCC
    img = np.full((h, w), UNK, np.uint8)
    img[logodds < L_FREE_MAX] = FREE
    img[logodds > L_OCC_MIN] = OCC
    _write(out, name, img, (-1.0, -1.0))
    return img


def slam(out: Path) -> None:
    """Five maps made as a SLAM run makes them (`_slam_render`), on five of the plans above at
    new rotations, each from a route that leaves some rooms seen only through their doors."""
    out.mkdir(parents=True, exist_ok=True)
    _slam_render(out, "school18_slam", (18, 10), _school_solid, _school_rooms, -2.0, 301,
                 [(1.0, 5.0), (3.0, 5.0), (3.0, 2.5), (1.5, 2.5), (4.5, 2.8), (3.0, 3.0),
                  (3.0, 5.0), (9.5, 5.0), (9.5, 7.3), (8.0, 7.2), (11.0, 7.4), (9.5, 7.0),
                  (9.5, 5.0), (17.0, 5.0)])
    _slam_render(out, "clinic10_slam", (10, 8), _clinic_solid, _clinic_rooms, 4.0, 302,
                 [(0.6, 4.0), (3.7, 4.0), (3.7, 1.8), (3.7, 4.0), (8.9, 4.0), (8.9, 6.3),
                  (8.9, 4.0), (9.5, 4.0)])
    _slam_render(out, "house14_slam", (14, 11), _house_solid, _house_rooms, -3.0, 303,
                 [(2.0, 3.5), (3.5, 2.45), (6.5, 2.45), (8.0, 2.5), (9.5, 3.95), (11.5, 3.0),
                  (12.5, 2.5), (9.5, 3.95), (7.0, 2.45), (3.5, 2.45), (2.95, 4.5), (2.95, 7.5)])
    _slam_render(out, "hall25_slam", (25, 12), _hall25_solid, _one_room(25, 12), 2.0, 304,
                 [(1.5, 6.0), (23.0, 6.0), (23.0, 10.5), (12.0, 10.5)])
    _slam_render(out, "apt12_slam", (12, 9), _apt_solid, _apt_rooms, -5.0, 305,
                 [(3.0, 6.0), (4.6, 5.0), (4.6, 3.0), (3.0, 2.0), (4.6, 3.0), (6.0, 2.6),
                  (8.0, 2.6), (6.0, 2.6), (4.6, 5.0), (6.0, 6.6)])
    print(f"wrote {len(list(out.glob('*.yaml')))} maps to {out}")


def _library_rooms(U, V):
    """A 16 m x 11 m reading room; two 3 m x 3.5 m study rooms along its right side behind a
    wall at x = 12.9-13.0 m, each through a 0.9 m door."""
    outline = _box(U, V, 0, 0, 16, 11)
    r = outline & ~_box(U, V, 12.9, 0, 13.0, 7.2) & ~_box(U, V, 13.0, 3.45, 16, 3.55)
    r &= ~_box(U, V, 13.0, 7.1, 16, 7.2)
    r |= _box(U, V, 12.85, 1.2, 13.05, 2.1) | _box(U, V, 12.85, 5.0, 13.05, 5.9)
    return r & outline


def _library_solid(U, V):
    """Six 4 m x 0.5 m shelf rows with 1.4 m aisles, a 2.5 m x 0.8 m desk, a table in each
    study room, four round tables at the top."""
    s = np.zeros_like(U, dtype=bool)
    for i in range(6):
        x0 = 1.5 + i * 1.9
        s |= _box(U, V, x0, 1.5, x0 + 0.5, 5.5)
    s |= _box(U, V, 4.0, 9.6, 6.5, 10.4)
    s |= _box(U, V, 14.0, 1.2, 15.2, 2.2) | _box(U, V, 14.0, 4.8, 15.2, 5.8)
    for cx in (2.5, 5.5, 8.5, 11.0):
        s |= (U - cx) ** 2 + (V - 7.6) ** 2 < 0.45**2
    return s


def _dorm_rooms(U, V):
    """A 20 m x 8 m floor: a 1.8 m corridor (y 3.1-4.9), five 3.7 m x 3 m rooms each side through
    0.9 m doors, a 1.5 m x 8 m stair hall at the right end."""
    outline = _box(U, V, 0, 0, 20, 8)
    r = outline & ~_box(U, V, 0, 3.0, 18.5, 3.1) & ~_box(U, V, 0, 4.9, 18.5, 5.0)
    for k in range(1, 5):
        x = 3.7 * k
        r &= ~_box(U, V, x - 0.05, 0, x + 0.05, 3.1) & ~_box(U, V, x - 0.05, 4.9, x + 0.05, 8)
    r &= ~_box(U, V, 18.45, 0, 18.55, 3.1) & ~_box(U, V, 18.45, 4.9, 18.55, 8)
    for k in range(5):
        x0 = 3.7 * k + 1.4
        r |= _box(U, V, x0, 2.95, x0 + 0.9, 3.15) | _box(U, V, x0 + 0.6, 4.85, x0 + 1.5, 5.05)
    return r & outline


def _dorm_solid(U, V):
    """A bed (2 m x 0.9 m) against the outer wall and a desk in each room."""
    s = np.zeros_like(U, dtype=bool)
    for k in range(5):
        x0 = 3.7 * k
        s |= _box(U, V, x0 + 0.2, 0.2, x0 + 2.2, 1.1) | _box(U, V, x0 + 2.7, 1.8, x0 + 3.5, 2.4)
        s |= _box(U, V, x0 + 1.3, 6.9, x0 + 3.3, 7.8) | _box(U, V, x0 + 0.2, 5.6, x0 + 0.8, 6.4)
    return s


def _garage_rooms(U, V):
    """A 22 m x 14 m garage floor with a 4 m x 4 m stair core cut from its top left corner."""
    return _box(U, V, 0, 0, 22, 14) & ~_box(U, V, 0, 10, 4, 14)


def _garage_solid(U, V):
    """A 4 x 3 grid of 0.5 m square pillars 5 m apart, six parked cars (4.2 m x 1.8 m), a
    0.3 m x 5 m ramp wall."""
    s = np.zeros_like(U, dtype=bool)
    for px in (4.5, 9.5, 14.5, 19.5):
        for py in (3.5, 7.5, 11.5):
            s |= _box(U, V, px - 0.25, py - 0.25, px + 0.25, py + 0.25)
    for cx, cy in ((6.0, 1.2), (12.0, 1.2), (17.0, 1.2), (7.0, 12.8), (12.0, 12.8),
                   (17.0, 9.5)):
        s |= _box(U, V, cx - 2.1, cy - 0.9, cx + 2.1, cy + 0.9)
    s |= _box(U, V, 21.0 - 0.15, 4.0, 21.0 + 0.15, 9.0)
    return s


def _flat_rooms(U, V):
    """A 9 m x 7 m flat: a living room (left), a kitchen (top right) through a 1.2 m opening,
    a bedroom (bottom right) through a 0.8 m door, a 2 m x 2 m bathroom off the bedroom
    through a 0.7 m door."""
    outline = _box(U, V, 0, 0, 9, 7)
    r = outline & ~_box(U, V, 4.95, 0, 5.05, 7) & ~_box(U, V, 5.05, 3.45, 9, 3.55)
    r &= ~_box(U, V, 6.95, 0, 7.05, 2.0) & ~_box(U, V, 7.05, 1.95, 9, 2.05)
    r |= _box(U, V, 4.9, 4.8, 5.1, 6.0) | _box(U, V, 4.9, 1.0, 5.1, 1.8)
    r |= _box(U, V, 7.9, 1.9, 8.6, 2.1)
    return r & outline


def _flat_solid(U, V):
    """A sofa, a round coffee table and a shelf (living room), an island (kitchen), a bed."""
    s = _box(U, V, 0.3, 0.3, 2.5, 1.2) | ((U - 1.6) ** 2 + (V - 2.4) ** 2 < 0.35**2)
    s |= _box(U, V, 0.2, 5.8, 3.0, 6.6) | _box(U, V, 6.2, 4.8, 7.8, 5.6)
    s |= _box(U, V, 5.4, 0.9, 6.6, 2.9)
    return s


def _lobby_rooms(U, V):
    """A 26 m x 16 m lobby: an 18 m x 16 m hall, a round atrium (4 m radius) bulging from its
    right side, a 1.5 m corridor at y 12-13.5 to two offices about 3.8 m x 2.4 m at the right
    (0.9 m doors), and an 8 m x 6 m annex below it. The atrium cuts the annex's wall with the
    hall open between y = 2 and 6 m; a 1.2 m door joins them lower down too."""
    hall = _box(U, V, 0, 0, 18, 16)
    atrium = (U - 18.0) ** 2 + (V - 6.0) ** 2 < 4.0**2
    corridor = _box(U, V, 18, 12, 26, 13.5)
    offices = _box(U, V, 18.1, 13.6, 21.9, 16) | _box(U, V, 22.1, 13.6, 26, 16)
    doors = _box(U, V, 19.5, 13.4, 20.4, 13.7) | _box(U, V, 23.5, 13.4, 24.4, 13.7)
    annex = _box(U, V, 18, 0, 26, 6) & ~_box(U, V, 18, 0, 18.1, 6)
    gap = _box(U, V, 17.9, 0.5, 18.2, 1.7)  # a 1.2 m door from the hall, below the atrium
    return hall | atrium | corridor | offices | doors | annex | gap


def _lobby_solid(U, V):
    """Three sofa groups (2.2 m x 0.9 m sofas round a table), a reception desk, a round
    planter in the atrium, desks in the offices, shelves in the annex."""
    s = np.zeros_like(U, dtype=bool)
    for cx, cy in ((4.0, 4.0), (10.0, 11.0), (4.0, 12.0)):
        s |= _box(U, V, cx - 1.1, cy - 1.6, cx + 1.1, cy - 0.7)
        s |= _box(U, V, cx - 1.1, cy + 0.7, cx + 1.1, cy + 1.6)
        s |= (U - cx) ** 2 + (V - cy) ** 2 < 0.35**2
    s |= _box(U, V, 11.0, 3.0, 14.0, 4.0) | ((U - 19.0) ** 2 + (V - 6.5) ** 2 < 0.8**2)
    s |= _box(U, V, 19.0, 14.8, 20.8, 15.6) | _box(U, V, 23.0, 14.8, 24.8, 15.6)
    for x0 in (20.0, 23.0):
        s |= _box(U, V, x0, 1.0, x0 + 0.5, 4.5)
    return s


def blind(out: Path) -> None:
    """Five more layouts (a library, a dormitory floor, a parking garage, a small flat, a lobby
    with an atrium), made after aaca15c and run once with the shipped settings: a check on maps no
    setting was chosen on. The dormitory and the lobby are made as a SLAM run makes them."""
    out.mkdir(parents=True, exist_ok=True)
    _render(out, "library16", (16, 11), _library_solid, _library_rooms, 5.0, 401, SPECKS)
    _slam_render(out, "dorm20_slam", (20, 8), _dorm_solid, _dorm_rooms, -2.5, 402,
                 [(1.0, 4.0), (6.0, 4.0), (6.7, 6.3), (6.0, 4.0), (13.0, 4.0), (13.4, 2.0),
                  (13.0, 4.0), (19.2, 4.0), (19.2, 7.0)])
    _render(out, "garage22", (22, 14), _garage_solid, _garage_rooms, 1.0, 403, 0.0)
    _render(out, "flat9", (9, 7), _flat_solid, _flat_rooms, -8.0, 404, SPECKS)
    _slam_render(out, "lobby26_slam", (26, 16), _lobby_solid, _lobby_rooms, 0.5, 405,
                 [(2.0, 8.0), (15.0, 8.0), (17.0, 6.0), (15.0, 8.0), (16.0, 12.7), (25.0, 12.7),
                  (20.0, 12.7), (20.0, 15.0)])
    print(f"wrote {len(list(out.glob('*.yaml')))} maps to {out}")


if __name__ == "__main__":
    flags = ("--held-out", "--families", "--fresh", "--slam", "--blind")
    if {"-h", "--help"} & set(sys.argv[1:]):
        print(__doc__.split("\n\n")[0])
        print("usage: make_unseen_maps.py OUT_DIR [" + " | ".join(flags) + "]")
        sys.exit(0)
    args = [a for a in sys.argv[1:] if a not in flags]
    target = Path(args[0] if args else "unseen_maps")
    if "--held-out" in sys.argv[1:]:
        held_out(target)
    elif "--families" in sys.argv[1:]:
        families(target)
    elif "--fresh" in sys.argv[1:]:
        fresh(target)
    elif "--slam" in sys.argv[1:]:
        slam(target)
    elif "--blind" in sys.argv[1:]:
        blind(target)
    else:
        main(target)
