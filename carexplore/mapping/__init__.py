"""Mapping: the log-odds occupancy grid (Eq. 1) and beam traversal through it.

`grid.OccupancyGrid` folds lidar scans into the map; `raycast` cuts beams into the cells they
cross (Amanatides-Woo, or constant steps for Uniform-FSMI), the (p, edges, n) batches that
`carexplore.mi` scores.
"""
