# The project's own floor plan (drawn by draw_floor_plan.py in this folder), in ROS map_server
# format with map_saver's thresholds: 254 free, 205 unknown, 0 occupied.
image: floor_plan.png
resolution: 0.05
origin: [0.0, 0.0, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
