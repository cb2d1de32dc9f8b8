"""The planar ground robot of §VI.B (Zhang et al., ICRA 2019): scan-location selection by MI.

A disk robot with a 360° lidar. `Explorer` drives it with the grid strategies of
`explore.strategies` (`GridMI`: the candidate scanning location with the most MI per metre of
grid-Dijkstra route, `plan.routes`; `GridFrontier`: the nearest frontier by the same routes)
whenever the scenario's robot kind is "ground"; `GroundExplorer` is kept as its name for that use.
"""

from __future__ import annotations

from carexplore.explore.loop import Explorer

GroundExplorer = Explorer
