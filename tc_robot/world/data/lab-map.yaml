# ROS map_server map (the bundled example): a 5 m x 4 m lab with walls, a cabinet, a partition
# and an unmapped corner. The last five keys are tc-robot's own.
image: lab-map.pgm
resolution: 0.05
origin: [-1.0, -0.5, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
mode: trinary
name: lab-map
description: "ROS map_server example: a 5 m x 4 m lab (walls, a cabinet, a partition wall, an unknown corner); L = 6 m."
cell_size: 0.34
cable_length: 6.0
base: [-0.56, -0.06]
