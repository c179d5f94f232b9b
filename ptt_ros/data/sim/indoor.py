"""Procedural indoor scenes and a robot's or hand-held sensor's walk through them.

'office': a corridor with rooms on both sides behind walls with doors (some glazed), desks, chairs, cabinets and
boxes against the walls. 'warehouse': a hall with rows of shelving racks (uprights, decks, loads), aisles between
them and pallets at the ends. Everything is axis-aligned boxes; the walk's path keeps clear of them.

`build_indoor(rng, kind)` -> ((vertices, triangles, material, reflectivity) as scene.build_scene, path (P, 2) the
walk's waypoints); `walk(path, rng, frames, rate)` -> (frames, 4, 4) world poses of the sensor.
"""
from collections import defaultdict

import numpy as np

import ptt_ros.data.sim.mesh as mesh
from ptt_ros.data.sim.trajectory import pose_at

KINDS = ('office', 'warehouse')
WALL = 0.12          # wall thickness (m)
DOOR_HEIGHT = 2.1


class Boxes:
    """Axis-aligned boxes given by two corners, meshed in one batch per material."""

    def __init__(self):
        self.items = defaultdict(list)

    def add(self, material, lo, hi):
        self.items[material].append((*lo, *hi))

    def emit(self, builder):
        for material, corners in sorted(self.items.items()):
            b = np.asarray(corners, dtype=np.float64)
            lo, hi = np.minimum(b[:, :3], b[:, 3:]), np.maximum(b[:, :3], b[:, 3:])
            verts, faces = mesh.boxes((lo + hi) / 2, hi - lo, np.zeros(len(b)))
            builder.add(verts, faces, material, per=12)


def _shell(boxes, x0, x1, y0, y1, height):
    """Floor, ceiling and four outer walls of the rectangle [x0, x1] x [y0, y1]."""
    boxes.add('concrete', (x0 - WALL, y0 - WALL, -0.1), (x1 + WALL, y1 + WALL, 0.0))
    boxes.add('concrete', (x0 - WALL, y0 - WALL, height), (x1 + WALL, y1 + WALL, height + 0.1))
    for lo, hi in (((x0 - WALL, y0 - WALL), (x0, y1 + WALL)), ((x1, y0 - WALL), (x1 + WALL, y1 + WALL)),
                   ((x0, y0 - WALL), (x1, y0)), ((x0, y1), (x1, y1 + WALL))):
        boxes.add('facade', (*lo, 0.0), (*hi, height))


def _furniture(boxes, rng, x0, x1, y_wall, y_inner):
    """Desks, chairs, cabinets and boxes along the wall at y_wall of a room spanning [x0, x1], its free side
    towards y_inner (the furniture stays within 1 m of the wall)."""
    side = np.sign(y_inner - y_wall)
    x = x0 + 0.3
    while x < x1 - 0.8:
        width = rng.uniform(0.6, 1.8)
        if x + width > x1 - 0.2:
            break
        depth = rng.uniform(0.4, 0.8)
        y_a, y_b = y_wall + side * 0.05, y_wall + side * (0.05 + depth)
        kind = rng.choice(['desk', 'cabinet', 'boxes', 'gap'], p=[0.4, 0.3, 0.2, 0.1])
        if kind == 'desk':
            top = rng.uniform(0.70, 0.78)
            boxes.add('car', (x, y_a, top - 0.03), (x + width, y_b, top))
            for lx in (x + 0.03, x + width - 0.08):
                for ly in (y_a, y_b - side * 0.05):
                    boxes.add('metal', (lx, ly, 0.0), (lx + 0.05, ly + side * 0.05, top - 0.03))
            if rng.random() < 0.7:    # a chair in front of it
                cx = x + width / 2 + rng.uniform(-0.2, 0.2)
                cy = y_b + side * rng.uniform(0.15, 0.3)
                boxes.add('car', (cx - 0.25, cy, 0.42), (cx + 0.25, cy + side * 0.45, 0.48))
                boxes.add('car', (cx - 0.25, cy + side * 0.4, 0.48), (cx + 0.25, cy + side * 0.45, 0.95))
        elif kind == 'cabinet':
            boxes.add('metal', (x, y_a, 0.0), (x + width, y_b, rng.uniform(0.9, 2.1)))
        elif kind == 'boxes':
            for _ in range(rng.integers(1, 4)):
                s = rng.uniform(0.3, 0.6)
                bx = x + rng.uniform(0, max(width - s, 0.01))
                boxes.add('sidewalk', (bx, y_a, 0.0), (bx + s, y_a + side * s, s * rng.uniform(0.6, 1.2)))
        x += width + rng.uniform(0.1, 0.6)


def _office(rng):
    """(Boxes, path) of a corridor with rooms on both sides."""
    boxes = Boxes()
    length, corridor = rng.uniform(30.0, 50.0), rng.uniform(1.8, 3.0)
    depth, height = rng.uniform(4.0, 6.0), rng.uniform(2.6, 3.4)
    half = corridor / 2
    _shell(boxes, -1.0, length + 1.0, -half - depth, half + depth, height)
    path = [(-0.3, 0.0)]
    for side in (-1.0, 1.0):
        x, wall_y = -1.0, side * half
        glazed = rng.random() < 0.3
        while x < length + 0.5:
            width = min(rng.uniform(3.0, 6.0), length + 1.0 - x)
            door = x + rng.uniform(0.4, max(width - 1.6, 0.5))
            door_w = rng.uniform(0.9, 1.2)
            wall = 'glass' if glazed else 'facade'
            for a, b in ((x, door), (door + door_w, x + width)):
                if b - a > 0.05:
                    boxes.add(wall, (a, wall_y - WALL / 2, 0.0), (b, wall_y + WALL / 2, height))
            boxes.add('facade', (door, wall_y - WALL / 2, DOOR_HEIGHT), (door + door_w, wall_y + WALL / 2, height))
            if x + width < length + 0.9:   # the partition to the next room
                boxes.add('facade', (x + width - WALL / 2, wall_y, 0.0),
                          (x + width + WALL / 2, side * (half + depth), height))
            outer = side * (half + depth)
            _furniture(boxes, rng, x + 0.2, x + width - 0.2, outer, wall_y)
            if width > 2.5 and rng.random() < 0.5:
                _furniture(boxes, rng, door + door_w + 0.3, x + width - 0.3, wall_y + side * WALL / 2, outer)
            if rng.random() < 0.4 and 0.0 < door < length - 1.0:   # a visit into the room through its door
                mid = door + door_w / 2
                path += [(mid, 0.0), (mid, side * (half + depth / 2)), (mid, 0.0)]
            x += width
    path.append((length + 0.3, 0.0))
    order = np.argsort([p[0] for p in path], kind='stable')
    return boxes, np.asarray(path)[order]


def _warehouse(rng):
    """(Boxes, path) of a hall with rows of shelving racks and aisles between them."""
    boxes = Boxes()
    length, height = rng.uniform(30.0, 60.0), rng.uniform(6.0, 10.0)
    depth, aisle = rng.uniform(1.0, 1.3), rng.uniform(2.6, 3.6)
    rows = int(rng.integers(3, 7))
    rack_h, level = rng.uniform(3.0, 5.5), rng.uniform(1.2, 1.8)
    bay = 2.7
    end = rng.uniform(3.0, 5.0)   # free zone at both ends
    width = rows * 2 * depth + (rows + 1) * aisle
    y0 = -width / 2
    _shell(boxes, 0.0, length, y0, -y0, height)
    aisles = []
    for r in range(rows + 1):
        aisles.append(y0 + aisle / 2 + r * (aisle + 2 * depth))
        if r == rows:
            break
        ya = y0 + aisle + r * (aisle + 2 * depth)
        yb = ya + 2 * depth               # two racks back to back
        xs = np.arange(end, length - end - bay + 1e-6, bay)
        for bx in np.append(xs, xs[-1] + bay if len(xs) else end):
            for y in (ya, yb - 0.08, ya + depth - 0.04):
                boxes.add('metal', (bx, y, 0.0), (bx + 0.08, y + 0.08, rack_h))
        for z in np.arange(0.15, rack_h, level):
            for bx in xs:
                boxes.add('metal', (bx, ya, z), (bx + bay, yb, z + 0.08))
                for ys in (ya, ya + depth):
                    if rng.random() < 0.65:
                        lw, lh = rng.uniform(1.8, 2.5), rng.uniform(0.5, min(level - 0.2, 1.4))
                        lx = bx + (bay - lw) / 2
                        boxes.add('sidewalk', (lx, ys + 0.05, z + 0.08), (lx + lw, ys + depth - 0.05, z + 0.08 + lh))
    for x_end in (0.4, length - 1.6):   # pallets along both ends' walls
        for y in np.arange(y0 + 0.5, -y0 - 1.2, rng.uniform(1.5, 3.0)):
            if rng.random() < 0.5:
                boxes.add('sidewalk', (x_end, y, 0.0), (x_end + 1.2, y + 1.0, rng.uniform(0.15, 1.5)))
    path = []
    for k, y in enumerate(aisles):     # up one aisle and down the next
        xs = (end / 2, length - end / 2) if k % 2 == 0 else (length - end / 2, end / 2)
        path += [(xs[0], y), (xs[1], y)]
    return boxes, np.asarray(path)


def build_indoor(rng, kind):
    """A seeded indoor scene of `kind` (KINDS) -> (mesh arrays, path (P, 2))."""
    boxes, path = {'office': _office, 'warehouse': _warehouse}[kind](rng)
    builder = mesh.MeshBuilder(rng)
    boxes.emit(builder)
    return builder.build(), path


def walk(path, rng, frames, rate=10.0):
    """Poses (frames, 4, 4) of a sensor carried along the polyline `path` (P, 2) at a walking pace, its heading
    smoothed through the corners and panned side to side, a little pitch and roll, back along the path when it
    ends."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s_path = np.concatenate([[0.0], np.cumsum(seg)])
    speed = rng.uniform(0.5, 1.2)
    t = np.arange(frames) / rate
    s = t * speed % (2 * s_path[-1])
    s = np.where(s > s_path[-1], 2 * s_path[-1] - s, s)          # back along the path
    xy = np.stack([np.interp(s, s_path, path[:, 0]), np.interp(s, s_path, path[:, 1])], axis=1)
    ahead = np.clip(s + np.where(np.gradient(s) >= 0, 1.0, -1.0), 0.0, s_path[-1])
    look = np.stack([np.interp(ahead, s_path, path[:, 0]), np.interp(ahead, s_path, path[:, 1])], axis=1) - xy
    heading = np.unwrap(np.arctan2(look[:, 1], look[:, 0] + 1e-9))
    window = max(int(rate), 1)
    heading = np.convolve(np.pad(heading, window, mode='edge'), np.ones(2 * window + 1) / (2 * window + 1),
                          mode='same')[window:-window]
    pan = np.radians(rng.uniform(0.0, 40.0)) * np.sin(2 * np.pi * t / rng.uniform(4.0, 10.0) + rng.uniform(0, 6.3))
    tilt = [np.radians(rng.uniform(0.5, 3.0)) * np.sin(2 * np.pi * rng.uniform(0.1, 0.5) * t + rng.uniform(0, 6.3))
            for _ in range(2)]
    z = rng.uniform(0.5, 1.5) + 0.02 * np.sin(2 * np.pi * 1.8 * t)
    return np.stack([pose_at(xy[k], z[k], heading[k] + pan[k], (0.0, 0.0), tilt[0][k], tilt[1][k])
                     for k in range(frames)])
