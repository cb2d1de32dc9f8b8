# ROS map_server map written by make_slam_map.py
image: slam_room.pgm
resolution: 0.05
origin: [-0.25, -0.25, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
mode: trinary
