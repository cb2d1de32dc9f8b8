"""Planning: trees of feasible paths and their scores.

`tree` (plain-array trees, no OMPL), `rrt` (RRT* in a Reeds-Shepp space: the only OMPL
importer), `pathscore` (the fused MI scorer the app uses), `scoring` (the staged reference
scorer and the beam-independence walk of Charrow et al.), `frontier` (frontier clusters and
the nearest-frontier choice).
"""
