"""Writes the SLAM-like ROS map_server map `slam_room.pgm` + `slam_room.yaml` (run from anywhere:
`uv run python worlds/maps/make_slam_map.py`). The committed files are its output (seeded).

What a map built by a SLAM package looks like, unlike the clean `office` map: 0.05 m pixels,
map_server's trinary convention (254 free, 0 occupied, 205 unknown); an irregular 10 m x 7 m
room (two bevelled corners, an alcove) whose walls are 1-3 pixels thick with a ragged,
staircase inner edge (each wall pixel column jitters by up to 2 pixels); round pillars and boxes
seen only from outside: a 1-2 pixel occupied rim around an unknown interior, the rim broken in
places so that unknown pixels touch free space; a few unknown speckles along the walls. Unknown
space outside the walls. Every gap between obstacles is at least 1.3 m (the car fits).
"""

from pathlib import Path

import numpy as np

from carexplore.sim.rosmap import write_ros_map

RES = 0.05  # [m] per pixel
W, H = 210, 170  # pixels: 10.5 m x 8.5 m
ORIGIN = (-0.25, -0.25)  # [m] the lower-left corner of the image in the world
FREE, OCC, UNKNOWN = 254, 0, 205
SEED = 7


def main() -> None:
    rng = np.random.default_rng(SEED)
    img = np.full((H, W), UNKNOWN, dtype=np.uint8)  # row 0 = bottom here; flipped when written
    x = (np.arange(W) + 0.5) * RES + ORIGIN[0]  # [m] pixel centres in world coordinates
    y = (np.arange(H) + 0.5) * RES + ORIGIN[1]
    X, Y = np.meshgrid(x, y)

    # The room: [0, 10] x [0, 7] less two bevelled corners, plus an alcove on the top wall.
    room = (X > 0) & (X < 10) & (Y > 0) & (Y < 7)
    room &= ~((X + Y) < 1.2)  # bevel, lower left
    room &= ~((10 - X) + (7 - Y) < 2.0)  # bevel, upper right
    room |= (X > 3.0) & (X < 5.0) & (Y >= 7) & (Y < 8.0)  # the alcove
    # Ragged inner edge: erode the room by a random 0-2 pixels along its boundary, per pixel.
    from scipy import ndimage

    dist = ndimage.distance_transform_edt(room)
    jitter = ndimage.uniform_filter(rng.random((H, W)), size=5) * 4.0  # smooth-ish 0..~3 px
    free = room & (dist > 1.0 + jitter)
    wall = room & ~free
    wall |= ndimage.binary_dilation(room, iterations=1) & ~room  # a closed outer rim
    img[wall] = OCC
    img[free] = FREE

    def obstacle(inside: np.ndarray, gaps: int) -> None:
        """An obstacle seen from outside only: an occupied rim, an unknown interior, rim gaps."""
        rim = ndimage.binary_dilation(inside, iterations=2) & ~inside
        iy, ix = np.nonzero(rim)
        for k in rng.choice(len(iy), size=gaps, replace=False):
            near = (np.abs(iy - iy[k]) <= 1) & (np.abs(ix - ix[k]) <= 1)
            rim[iy[near], ix[near]] = False  # the interior shows through
        img[inside] = UNKNOWN
        img[rim] = OCC

    pillars = [(2.5, 2.0, 0.20), (5.0, 2.0, 0.25), (7.5, 2.2, 0.20), (2.6, 4.8, 0.25),
               (5.2, 4.6, 0.20), (7.6, 4.7, 0.25)]
    for cx, cy, r in pillars:
        obstacle((X - cx) ** 2 + (Y - cy) ** 2 < r**2, gaps=2)
    boxes = [(8.9, 1.0, 0.5, 0.4), (1.0, 5.9, 0.6, 0.4)]  # centre x, y, half sizes
    for cx, cy, hx, hy in boxes:
        obstacle((np.abs(X - cx) < hx) & (np.abs(Y - cy) < hy), gaps=3)

    # Unknown speckles on the wall's inner edge (a laser that missed a few cells).
    edge = free & ndimage.binary_dilation(wall, iterations=1)
    iy, ix = np.nonzero(edge)
    pick = rng.choice(len(iy), size=40, replace=False)
    img[iy[pick], ix[pick]] = UNKNOWN

    here = Path(__file__).resolve().parent
    comment = f"carexplore SLAM-like map (make_slam_map.py, seed {SEED})"
    write_ros_map(here, "slam_room", img, RES, ORIGIN, comment, Path(__file__).name)


if __name__ == "__main__":
    main()
