"""Writes the example ROS map_server map `office.pgm` + `office.yaml` (run from anywhere:
`uv run python worlds/maps/make_office_map.py`). The committed files are its output.

An 8 m x 6 m image at 0.05 m/pixel, map_server's trinary convention: 254 free, 0 occupied,
205 unknown. Two rooms behind 0.15 m walls joined by a 1.6 m doorway, a half-wall, a round
pillar, a box and a bevelled corner (a staircase of pixels); unknown space outside the walls.
"""

from pathlib import Path

import numpy as np

from carexplore.sim.rosmap import write_ros_map

RES = 0.05  # [m] per pixel
W, H = 160, 120  # pixels: 8 m x 6 m
ORIGIN = (-1.0, -0.5)  # [m] the lower-left corner of the image in the world

FREE, OCC, UNKNOWN = 254, 0, 205


def main() -> None:
    img = np.full((H, W), UNKNOWN, dtype=np.uint8)  # row 0 = bottom here; flipped when written
    x = (np.arange(W) + 0.5) * RES  # [m] pixel centres in image coordinates
    y = (np.arange(H) + 0.5) * RES
    X, Y = np.meshgrid(x, y)

    def box(x0, y0, x1, y1, value):
        img[(X >= x0) & (X < x1) & (Y >= y0) & (Y < y1)] = value

    box(0.15, 0.15, 7.85, 5.85, OCC)  # the outer wall band, 0.15 m thick
    box(0.30, 0.30, 7.70, 5.70, FREE)  # the interior
    box(4.00, 0.30, 4.15, 2.20, OCC)  # the partition, with a doorway y in [2.2, 3.8]
    box(4.00, 3.80, 4.15, 5.70, OCC)
    box(4.15, 3.80, 6.00, 3.95, OCC)  # a half-wall in the right room (1.7 m gap to the wall)
    img[(X - 2.0) ** 2 + (Y - 3.0) ** 2 < 0.25**2] = OCC  # a round pillar, r = 0.25 m
    box(5.70, 1.20, 6.30, 1.60, OCC)  # a box
    img[(X < 1.3) & (Y > 4.7) & (Y - 4.7 > X - 0.3) & (img == FREE)] = OCC  # the bevelled corner

    here = Path(__file__).resolve().parent
    write_ros_map(here, "office", img, RES, ORIGIN, "carexplore example map",
                  Path(__file__).name)


if __name__ == "__main__":
    main()
