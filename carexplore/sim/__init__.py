"""Simulation: the pymunk world, the car and the ground robot, the lidar, and scenario loading.

`world.World` holds walls and robot (collisions, ray queries, the ground-truth free mask);
`vehicle` the kinematic bicycle / unicycle models and path followers; `lidar` the simulated
scans; `rosmap` reads ROS map_server maps; `scenario` loads a TOML or map.yaml into a
`carexplore.config.Scenario` (the part of configuration that needs the world).
"""
