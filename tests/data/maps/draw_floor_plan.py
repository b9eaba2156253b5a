#!/usr/bin/env python3
"""Draws `floor_plan.png`, the project's own indoor floor plan for the ROS map_server tests.

The plan is a map_saver-style occupancy image at 0.05 m per pixel (see floor_plan.yaml):
254 free, 0 occupied (walls, furniture), 205 unknown (outside the building and one cupboard
the imagined robot never saw inside). It is 21 m x 15 m: four offices north of a 2 m corridor,
a lab and a hall south of it, 1.2 m doors, a door between two offices, and some furniture.
Every shape is a rectangle given in metres below, so the drawing can be read and changed here.

Only the Python standard library is used (zlib for the PNG). Run from anywhere:

    python3 tests/data/maps/draw_floor_plan.py

and commit the PNG it writes beside this script. The output is deterministic.
"""

import os
import struct
import zlib

RESOLUTION = 0.05  # metres per pixel, as in floor_plan.yaml
WIDTH_M, HEIGHT_M = 21.0, 15.0
FREE, OCCUPIED, UNKNOWN = 254, 0, 205

width, height = round(WIDTH_M / RESOLUTION), round(HEIGHT_M / RESOLUTION)
pixels = [[UNKNOWN] * width for _ in range(height)]


def rect(x0, y0, x1, y1, value):
    """Fills [x0, x1) x [y0, y1) in metres (x right, y down from the image's top-left corner)."""
    for row in range(round(y0 / RESOLUTION), round(y1 / RESOLUTION)):
        for col in range(round(x0 / RESOLUTION), round(x1 / RESOLUTION)):
            pixels[row][col] = value


WALL = 0.15  # inner walls; the outer wall is 0.2 m

# The building: outer wall, free inside.
rect(0.5, 0.5, 20.5, 14.5, OCCUPIED)
rect(0.7, 0.7, 20.3, 14.3, FREE)

# The corridor runs east-west between y = 6.5 and y = 8.65.
rect(0.7, 6.5, 20.3, 6.5 + WALL, OCCUPIED)
rect(0.7, 8.5, 20.3, 8.5 + WALL, OCCUPIED)

# Four offices north of the corridor, each with a door onto it.
for x in (5.5, 10.5, 15.5):
    rect(x, 0.7, x + WALL, 6.5, OCCUPIED)
for centre in (3.0, 8.0, 13.0, 18.0):
    rect(centre - 0.6, 6.5, centre + 0.6, 6.5 + WALL, FREE)
# A connecting door between the second and third offices.
rect(10.5, 2.0, 10.5 + WALL, 3.2, FREE)

# South of the corridor: a lab (west) and a hall (east), the hall with two doors.
rect(8.5, 8.5, 8.5 + WALL, 14.3, OCCUPIED)
for centre in (4.0, 14.0, 19.0):
    rect(centre - 0.6, 8.5, centre + 0.6, 8.5 + WALL, FREE)

# Furniture: a desk in the first office, a bench along the lab's south wall, a table and a
# pillar in the hall; a cupboard in the second office that was never seen inside (unknown).
rect(1.2, 1.2, 3.0, 2.0, OCCUPIED)
rect(1.0, 12.8, 6.0, 14.3, OCCUPIED)
rect(12.0, 10.5, 15.0, 12.0, OCCUPIED)
rect(17.0, 11.0, 17.5, 11.5, OCCUPIED)
rect(6.5, 2.0, 7.5, 3.0, UNKNOWN)


def png_greyscale(rows):
    """An 8-bit greyscale PNG of `rows` (no filtering), as bytes."""
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    header = struct.pack(">IIBBBBB", len(rows[0]), len(rows), 8, 0, 0, 0, 0)
    raw = b"".join(b"\x00" + bytes(row) for row in rows)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b"")


out = os.path.join(os.path.dirname(os.path.abspath(__file__)), "floor_plan.png")
with open(out, "wb") as f:
    f.write(png_greyscale(pixels))
print(f"wrote {out}: {width}x{height} pixels")
