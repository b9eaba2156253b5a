#!/usr/bin/env python3
"""Draws the three floor plans of thesis chapter 6 (6.8.2, figures 6.17-6.19), the project's own
drawings after the thesis's descriptions: a Hospital (rooms and corridors of different sizes and
widths, about 1000 m^2), an Office (20 equal rooms on one corridor of constant width, about
750 m^2) and a Banquet Hall (four large equal rooms on a wide corridor, about 500 m^2). The
areas are free floor area.

For each plan it writes, beside this script:

- `<plan>.png`, a map_saver-style occupancy image at 0.05 m per pixel (the thesis's resolution,
  6.8.1): 254 free, 0 occupied (walls), 205 unknown (outside the building);
- `<plan>.yaml`, its ROS map_server YAML (the keys and thresholds of
  tests/data/maps/floor_plan.yaml);
- `<plan>_gt_segmentation.png`, the ground-truth rooms in the convention of
  ipa_room_segmentation's evaluator: the same image with a line of value 0 drawn across every
  doorway (and across the opening where one corridor joins another), so each room and each
  corridor is one 8-connected region of pixels above 250.

Every wall and door is a rectangle given in metres below (x right, y down from the image's
top-left corner); outer walls are 0.2 m thick, inner walls 0.15 m, doors 0.9-1.2 m. All
coordinates are multiples of the 0.05 m pixel, so nothing depends on rounding. Only the Python
standard library is used (zlib for the PNG). Run from anywhere:

    python3 configs/maps/partition/draw_plans.py

and commit the files it writes. The output is deterministic.
"""

import os
import struct
import zlib

RESOLUTION = 0.05  # metres per pixel
FREE, OCCUPIED, UNKNOWN = 254, 0, 205
OUTER = 0.2  # outer wall thickness
WALL = 0.15  # inner wall thickness
MARGIN = 0.5  # unknown space around the building


def px(metres):
    """Metres to whole pixels (every coordinate here is a multiple of the pixel)."""
    return round(metres / RESOLUTION)


class Plan:
    """One floor plan: walls, doors, and the separators of the ground-truth image."""

    def __init__(self, name, inner_width_m, inner_height_m):
        # The free inside of the building is [x0, x1) x [y0, y1); the outer wall surrounds it.
        self.name = name
        self.x0 = self.y0 = MARGIN + OUTER
        self.x1 = self.x0 + inner_width_m
        self.y1 = self.y0 + inner_height_m
        width = px(self.x1 + OUTER + MARGIN)
        height = px(self.y1 + OUTER + MARGIN)
        self.pixels = [[UNKNOWN] * width for _ in range(height)]
        self.separators = []  # (row0, row1, col0, col1) in pixels, half-open
        self.rect(MARGIN, MARGIN, self.x1 + OUTER, self.y1 + OUTER, OCCUPIED)
        self.rect(self.x0, self.y0, self.x1, self.y1, FREE)

    def rect(self, x0, y0, x1, y1, value):
        """Fills [x0, x1) x [y0, y1) in metres."""
        for row in range(px(y0), px(y1)):
            for col in range(px(x0), px(x1)):
                self.pixels[row][col] = value

    def hwall(self, y, xa, xb):
        """An inner wall running east-west: [xa, xb) x [y, y + WALL)."""
        self.rect(xa, y, xb, y + WALL, OCCUPIED)

    def vwall(self, x, ya, yb):
        """An inner wall running north-south: [x, x + WALL) x [ya, yb)."""
        self.rect(x, ya, x + WALL, yb, OCCUPIED)

    def hdoor(self, y, centre, width, depth=WALL):
        """A door `width` wide centred on x = `centre` in the east-west wall at y; the
        ground-truth separator is the door's middle pixel row, across the whole opening."""
        xa, xb = centre - width / 2, centre + width / 2
        self.rect(xa, y, xb, y + depth, FREE)
        r0, r1 = px(y), px(y + depth)
        mid = (r0 + r1 - 1) // 2
        self.separators.append((mid, mid + 1, px(xa), px(xb)))

    def vdoor(self, x, centre, width, depth=WALL):
        """A door `width` wide centred on y = `centre` in the north-south wall at x; the
        separator is its middle pixel column."""
        ya, yb = centre - width / 2, centre + width / 2
        self.rect(x, ya, x + depth, yb, FREE)
        c0, c1 = px(x), px(x + depth)
        mid = (c0 + c1 - 1) // 2
        self.separators.append((px(ya), px(yb), mid, mid + 1))

    def ground_truth(self):
        """The plan with every separator drawn in (value 0)."""
        rows = [list(row) for row in self.pixels]
        for r0, r1, c0, c1 in self.separators:
            for row in range(r0, r1):
                for col in range(c0, c1):
                    rows[row][col] = OCCUPIED
        return rows

    def free_area_m2(self):
        return sum(row.count(FREE) for row in self.pixels) * RESOLUTION * RESOLUTION


def office():
    """Figure 6.18: 20 equal rooms, ten on each side of one east-west corridor 2 m wide. Each
    room is 5.0 m x 6.45 m inside with a 1.0 m door onto the corridor."""
    room_w, room_d, corridor = 5.0, 6.45, 2.0
    rooms_per_side = 10
    inner_w = rooms_per_side * room_w + (rooms_per_side - 1) * WALL
    inner_h = 2 * room_d + 2 * WALL + corridor
    plan = Plan("office", inner_w, inner_h)
    north_wall = plan.y0 + room_d
    south_wall = north_wall + WALL + corridor
    plan.hwall(north_wall, plan.x0, plan.x1)
    plan.hwall(south_wall, plan.x0, plan.x1)
    for i in range(rooms_per_side):
        left = plan.x0 + i * (room_w + WALL)
        if i > 0:
            plan.vwall(left - WALL, plan.y0, north_wall)
            plan.vwall(left - WALL, south_wall + WALL, plan.y1)
        centre = left + room_w / 2
        plan.hdoor(north_wall, centre, 1.0)
        plan.hdoor(south_wall, centre, 1.0)
    return plan


def banquet_hall():
    """Figure 6.19: four equal halls of 10.0 m x 10.45 m, two north and two south of an
    east-west corridor 4 m wide; each hall has two 1.2 m double doors onto the corridor."""
    hall_w, hall_d, corridor = 10.0, 10.45, 4.0
    plan = Plan("banquet_hall", 2 * hall_w + WALL, 2 * hall_d + 2 * WALL + corridor)
    north_wall = plan.y0 + hall_d
    south_wall = north_wall + WALL + corridor
    middle = plan.x0 + hall_w
    plan.hwall(north_wall, plan.x0, plan.x1)
    plan.hwall(south_wall, plan.x0, plan.x1)
    plan.vwall(middle, plan.y0, north_wall)
    plan.vwall(middle, south_wall + WALL, plan.y1)
    for left in (plan.x0, middle + WALL):
        for offset in (2.5, 7.5):
            plan.hdoor(north_wall, left + offset, 1.2)
            plan.hdoor(south_wall, left + offset, 1.2)
    return plan


def hospital():
    """Figure 6.17: rooms and corridors of different sizes and widths, 43.6 m x 23.8 m inside.

    - A main corridor 3 m wide runs east-west through the middle; north of it a reception hall
      (12 m), three patient rooms (4 m), a ward (9 m), two offices (3 m) and a store (3.55 m),
      all 7.15 m deep.
    - South of it a side corridor 2 m wide runs south from an opening in the main corridor's
      wall, and at its south end a service corridor 1.6 m wide turns east along the outer wall.
    - West of the side corridor: an operating theatre (8 m x 8 m) with a preparation room
      behind it (reached only through the theatre), and two rooms of 11 m.
    - East of it: three patient rooms (5 m wide, 3.7-3.85 m deep) on the side corridor, a laboratory with
      doors onto the main and the service corridor, a pharmacy, a storeroom and a staff room.
    """
    inner_w, inner_h = 43.6, 23.8
    plan = Plan("hospital", inner_w, inner_h)
    x0, y0, x1, y1 = plan.x0, plan.y0, plan.x1, plan.y1  # 0.7, 0.7, 44.3, 24.5

    # The main corridor: free y 8.0 .. 11.0.
    corr_n, corr_s = 7.85, 11.0
    plan.hwall(corr_n, x0, x1)
    plan.hwall(corr_s, x0, x1)

    # North rooms: dividing walls at these x (each WALL thick), doors onto the main corridor.
    north_walls = [12.7, 16.85, 21.0, 25.15, 34.3, 37.45, 40.6]
    for x in north_walls:
        plan.vwall(x, y0, corr_n)
    lefts = [x0] + [x + WALL for x in north_walls]
    rights = north_walls + [x1]
    widths = [1.2, 1.2, 1.2, 1.2, 1.2, 0.9, 0.9, 0.9]
    for left, right, width in zip(lefts, rights, widths):
        plan.hdoor(corr_n, (left + right) / 2, width)
    # The reception hall has a second door, near its west end.
    plan.hdoor(corr_n, 3.7, 1.2)

    # The side corridor: free x 20.0 .. 22.0, from the main corridor to the outer wall, joined to
    # the main corridor through an opening as wide as itself.
    side_w, side_e = 19.85, 22.0
    south_top = corr_s + WALL  # 11.15
    plan.vwall(side_w, south_top, y1)
    plan.vwall(side_e, south_top, y1)
    plan.hdoor(corr_s, 21.0, 2.0)

    # The service corridor: free y 22.9 .. 24.5, east of the side corridor, joined to it through
    # an opening as wide as itself.
    service_n = 22.75
    plan.hwall(service_n, side_e + WALL, x1)
    plan.vdoor(side_e, (service_n + WALL + y1) / 2, y1 - (service_n + WALL))

    # West of the side corridor: the theatre (8 m x 8 m) and its preparation room, then two
    # rooms of 11 m, the north one opening onto the main corridor, the south one onto the side
    # corridor.
    plan.vwall(8.7, south_top, y1)
    plan.hwall(19.15, x0, 8.7)
    plan.hdoor(corr_s, 4.7, 1.2)
    plan.hdoor(19.15, 4.7, 1.2)
    plan.hwall(17.0, 8.85, side_w)
    plan.hdoor(corr_s, 14.35, 1.2)
    plan.vdoor(side_w, 21.0, 1.2)

    # East of the side corridor: three patient rooms 5 m wide on it.
    patients_e = 27.15
    plan.vwall(patients_e, south_top, service_n)
    bounds = [south_top, 15.0, 18.85, service_n]
    for wall_y in bounds[1:-1]:
        plan.hwall(wall_y, side_e + WALL, patients_e)
    for top, bottom in zip(bounds[:-1], bounds[1:]):
        room_top = top if top == south_top else top + WALL
        plan.vdoor(side_e, (room_top + bottom) / 2, 1.2)

    # The laboratory (x 27.3 .. 35.3), doors onto the main and the service corridor.
    lab_e = 35.3
    plan.vwall(lab_e, south_top, service_n)
    plan.hdoor(corr_s, 31.3, 1.2)
    plan.hdoor(service_n, 31.3, 1.2)

    # The pharmacy (north), and the storeroom and staff room (south) east of the laboratory.
    plan.hwall(16.5, lab_e + WALL, x1)
    plan.vwall(39.45, 16.65, service_n)
    plan.hdoor(corr_s, 39.9, 1.2)
    plan.hdoor(service_n, 37.45, 0.9)
    plan.hdoor(service_n, 41.95, 0.9)
    return plan


def png_greyscale(rows):
    """An 8-bit greyscale PNG of `rows` (no filtering), as bytes."""
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    header = struct.pack(">IIBBBBB", len(rows[0]), len(rows), 8, 0, 0, 0, 0)
    raw = b"".join(b"\x00" + bytes(row) for row in rows)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b"")


YAML = """# {title}: the project's own drawing after thesis figure {figure} (drawn by draw_plans.py in this
# folder), in ROS map_server format with map_saver's thresholds: 254 free, 205 unknown, 0 occupied.
image: {name}.png
resolution: 0.05
origin: [0.0, 0.0, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
"""

here = os.path.dirname(os.path.abspath(__file__))
for plan, title, figure in ((hospital(), "Hospital", "6.17"), (office(), "Office", "6.18"), (banquet_hall(), "Banquet Hall", "6.19")):
    with open(os.path.join(here, f"{plan.name}.png"), "wb") as f:
        f.write(png_greyscale(plan.pixels))
    with open(os.path.join(here, f"{plan.name}_gt_segmentation.png"), "wb") as f:
        f.write(png_greyscale(plan.ground_truth()))
    with open(os.path.join(here, f"{plan.name}.yaml"), "w") as f:
        f.write(YAML.format(title=title, figure=figure, name=plan.name))
    height, width = len(plan.pixels), len(plan.pixels[0])
    print(f"{plan.name}: {width}x{height} pixels, {plan.free_area_m2():.2f} m^2 free, {len(plan.separators)} separators")
