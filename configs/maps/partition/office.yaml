# Office: the project's own drawing after thesis figure 6.18 (drawn by draw_plans.py in this
# folder), in ROS map_server format with map_saver's thresholds: 254 free, 205 unknown, 0 occupied.
image: office.png
resolution: 0.05
origin: [0.0, 0.0, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
