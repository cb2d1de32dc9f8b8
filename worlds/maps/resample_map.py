"""Writes a map_server map at another pixel size, for checks that nothing depends on 0.05 m
pixels (real maps come at 0.025, 0.05 or 0.1 m): `uv run python worlds/maps/resample_map.py
MAP.yaml OUT.yaml --factor 2` splits every pixel into 2 x 2 (the same walls at half the pixel
size); `--factor -2` joins 2 x 2 blocks (twice the pixel size): a block is occupied if any of its
pixels is, else unknown if any is, else free, so a wall never opens and a gap of one pixel
closes, as a coarser SLAM map would draw it.

Reads the map as carexplore does (`sim.rosmap.load_ros_map`: cropped to its floor, specks of
unobserved floor kept unknown) and writes map_server's trinary convention
(`sim.rosmap.trinary_image`, `sim.rosmap.write_ros_map`). The "Other pixel sizes" rows
of docs/exploration-log.md were made with it."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from carexplore.sim.rosmap import SAVER_UNKNOWN, load_ros_map, trinary_image, write_ros_map

FREE, OCC = 254, 0


def resampled(img: np.ndarray, factor: int) -> np.ndarray:
    """(ny, nx) uint8 map_server grey (254 free, 0 occupied, 205 unknown) at `factor` times
    the pixel count per axis (> 1), or joined in blocks of -`factor` (< -1; the edge rows and
    columns that do not fill a block are dropped)."""
    if factor > 1:
        return img.repeat(factor, axis=0).repeat(factor, axis=1)
    k = -factor
    ny, nx = img.shape[0] // k * k, img.shape[1] // k * k
    blocks = img[:ny, :nx].reshape(ny // k, k, nx // k, k).swapaxes(1, 2)
    blocks = blocks.reshape(ny // k, nx // k, k * k)
    out = np.full(blocks.shape[:2], FREE, np.uint8)
    out[(blocks == SAVER_UNKNOWN).any(axis=-1)] = SAVER_UNKNOWN
    out[(blocks == OCC).any(axis=-1)] = OCC
    return out


def main(src: Path, dst: Path, factor: int) -> None:
    ros = load_ros_map(src)
    img = trinary_image(ros)
    res = ros.resolution_m * -factor if factor < 0 else ros.resolution_m / factor
    out = resampled(img, factor)
    write_ros_map(dst.parent, dst.stem, out, res, ros.origin_xy_m,
                  f"{src.name} resampled by {factor}", "worlds/maps/resample_map.py")
    print(f"wrote {dst} ({out.shape[1]} x {out.shape[0]} pixels of {res:g} m)")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("src", type=Path, help="a map_server map.yaml")
    ap.add_argument("dst", type=Path, help="the yaml to write (its .pgm is written beside it)")
    ap.add_argument("--factor", type=int, required=True,
                    help="2, 3, ...: split each pixel; -2, -3, ...: join blocks of pixels")
    a = ap.parse_args()
    if a.factor in (-1, 0, 1):
        ap.error(f"--factor: {a.factor} changes nothing; use 2, 3, ... or -2, -3, ...")
    a.dst.parent.mkdir(parents=True, exist_ok=True)
    main(a.src, a.dst, a.factor)
