"""Procedural street scenes along a Route: terrain, road with markings, sidewalks with curbs, buildings with facade
relief, houses, parked cars, poles, signs, trees, hedges, fences, walls, guard rails.

`build_scene(route, terrain, rng, s_range)` -> vertices (V, 3) float32, triangles (T, 3) uint32, material (T,) uint8,
reflectivity (T,) float32, all in the world frame of the route.
"""
from collections import defaultdict

import numpy as np
from scipy.spatial import cKDTree

import ptt_ros.data.sim.mesh as mesh
from ptt_ros.data.sim.buildings import Buildings
from ptt_ros.data.sim.route import STYLE_NAMES
from ptt_ros.data.sim.street_objects import StreetObjects


class Parts:
    """Primitive parameters collected per (kind, material), meshed in one batch each by `emit`."""

    def __init__(self, rng):
        self.rng = rng
        self.items = defaultdict(lambda: defaultdict(list))

    def _refl(self, material, n, refl):
        if refl is None:
            lo, hi = mesh.MATERIALS[mesh.MATERIAL_ID[material]].reflectivity
            return self.rng.uniform(lo, hi, n)
        return np.broadcast_to(np.asarray(refl, dtype=np.float64), (n,))

    def add(self, kind, material, refl=None, **arrays):
        arrays = {k: np.asarray(v, dtype=np.float64) for k, v in arrays.items()}
        n = len(next(iter(arrays.values())))
        if n == 0:
            return
        store = self.items[(kind, material)]
        for key, value in arrays.items():
            store[key].append(value.reshape(n, -1) if value.ndim > 1 else value.reshape(n))
        store['refl'].append(self._refl(material, n, refl))

    def emit(self, builder):
        for (kind, material), store in sorted(self.items.items()):
            a = {k: np.concatenate(v) for k, v in store.items()}
            if kind == 'box':
                verts, faces = mesh.boxes(a['centres'], a['sizes'], a['yaws'])
                per = 12
            elif kind == 'gable':
                verts, faces = _gables(a['centres'], a['sizes'], a['yaws'])
                per = 8
            elif kind == 'prism':
                verts, faces = mesh.prisms(a['bases'], a['radii'], a['heights'], sides=6)
                per = 18
            elif kind == 'blob':
                verts, faces = mesh.blobs(a['centres'], a['radii'], self.rng, roughness=0.3)
                per = len(mesh._SPHERE_F)
            else:  # quads: corners (K, 12) -> (K, 4, 3)
                corners = a['corners'].reshape(-1, 4, 3)
                verts = corners.reshape(-1, 3)
                base = 4 * np.arange(len(corners))[:, None]
                faces = np.concatenate([base + [0, 1, 2], base + [0, 2, 3]], axis=1).reshape(-1, 3)
                per = 2
            builder.add(verts, faces, material, reflectivity=np.repeat(a['refl'], per))


def _gables(centres, sizes, yaws):
    """Gable roofs: base centre (K, 3), sizes (length, width, rise) (K, 3), ridge along own x."""
    l, w, h = sizes[:, 0:1] / 2, sizes[:, 1:2] / 2, sizes[:, 2:3]
    zero = np.zeros_like(l)
    local = np.stack([np.concatenate(c, 1) for c in (
        (-l, -w, zero), (l, -w, zero), (l, w, zero), (-l, w, zero), (-l, zero, h), (l, zero, h))], axis=1)
    faces = np.array([[0, 1, 5], [0, 5, 4], [3, 4, 5], [3, 5, 2], [0, 4, 3], [1, 2, 5], [0, 3, 2], [0, 2, 1]])
    return mesh._batch(local, faces, centres, yaws)


class SceneBuilder(StreetObjects, Buildings):
    """Places everything along route samples with s in s_range; objects never stand on any part of the road.
    The street objects (sim/street_objects.py) and buildings (sim/buildings.py) are placed by its mixins."""

    def __init__(self, route, terrain, rng, s_range):
        self.route, self.terrain, self.rng = route, terrain, rng
        self.s_lo, self.s_hi = max(0.0, s_range[0]), min(route.length, s_range[1])
        lo, hi = int(self.s_lo / route.step), int(np.ceil(self.s_hi / route.step)) + 1
        self.idx = np.arange(lo, min(hi, len(route.xy)))
        self.tree = cKDTree(route.xy[self.idx])
        self.parts = Parts(rng)

    # --- geometry helpers -------------------------------------------------------------------------------------
    def road_clearance(self, xy):
        """(..., 2) points -> distance beyond the road edge of the nearest centreline sample (negative on the road)."""
        flat = xy.reshape(-1, 2)
        dist, nearest = self.tree.query(flat)
        return (dist - self.route.road_half[self.idx[nearest]]).reshape(xy.shape[:-1])

    def ground(self, xy):
        return self.terrain.height(xy)

    def frame(self, s, lateral):
        """Anchor xy (K, 2), tangent (K, 2), normal (K, 2) at arc s and lateral offset."""
        xy, heading = self.route.at(s, lateral)
        t = np.stack([np.cos(heading), np.sin(heading)], -1)
        n = np.stack([-t[:, 1], t[:, 0]], -1)
        return xy, t, n, heading

    def along(self, s0, s1, gap, fill=1.0):
        """Positions from s0 to s1 with random gaps (range) and a keep probability."""
        n = int((s1 - s0) / max(gap[0], 0.1)) + 2
        s = s0 + np.cumsum(self.rng.uniform(gap[0], gap[1], n))
        s = s[s < s1]
        return s[self.rng.random(len(s)) < fill]

    def quads_along(self, material, s0, s1, lat_a, lat_b, dz_a, dz_b, ds=1.0, refl=None, solid=None):
        """Strips along the route between (lat_a, dz_a) and (lat_b, dz_b) (lateral offset, height above terrain).

        solid: optional (on, off) dash lengths. Vertical faces when lat_a == lat_b, horizontal when dz_a == dz_b.
        """
        if s1 - s0 < 0.1:
            return
        if solid is None:
            starts = np.arange(s0, s1, ds)
            ends = np.minimum(starts + ds, s1)
        else:
            on, off = solid
            starts = np.arange(s0, s1, on + off)
            ends = np.minimum(starts + on, s1)
        if len(starts) == 0:
            return
        corners = []
        for s, lat, dz in ((starts, lat_a, dz_a), (ends, lat_a, dz_a), (ends, lat_b, dz_b), (starts, lat_b, dz_b)):
            lat = np.broadcast_to(np.asarray(lat, dtype=np.float64), s.shape)
            xy, _ = self.route.at(s, lat)
            corners.append(np.concatenate([xy, (self.ground(xy) + dz)[:, None]], 1))
        corners = np.stack(corners, 1)
        # keep strips clear of other parts of the road (tight turns fold the inner side)
        wanted = np.minimum(np.abs(lat_a), np.abs(lat_b)) - self.route.value(starts, self.route.road_half)
        keep = np.all(self.road_clearance(corners[..., :2]) >= wanted[:, None] - 0.3, axis=1)
        self.parts.add('quad', material, refl=refl if refl is None else np.full(keep.sum(), refl),
                       corners=corners[keep].reshape(-1, 12))

    def slab_along(self, material, s0, s1, lat_in, lat_out, z_lo, z_hi, ds=2.0, refl=None):
        """A swept box (wall, hedge, curb, guard rail): faces toward the road, away from it, and the top."""
        if refl is None:
            lo, hi = mesh.MATERIALS[mesh.MATERIAL_ID[material]].reflectivity
            refl = self.rng.uniform(lo, hi)
        self.quads_along(material, s0, s1, lat_in, lat_in, z_lo, z_hi, ds, refl)
        self.quads_along(material, s0, s1, lat_out, lat_out, z_lo, z_hi, ds, refl)
        self.quads_along(material, s0, s1, lat_in, lat_out, z_hi, z_hi, ds, refl)

    def accept(self, s, side, lateral, half_u, depth, clearance):
        """Footprints (K,): rectangle from `lateral` outward `depth`, +-half_u along the road -> keep mask."""
        xy, t, n, _ = self.frame(s, side * lateral)
        pts = []
        for fu in (-1.0, 0.0, 1.0):
            for fv in (0.0, 0.5, 1.0):
                pts.append(xy + (fu * half_u)[:, None] * t + (side * fv * depth)[:, None] * n)
        pts = np.stack(pts, 1)
        return np.all(self.road_clearance(pts) >= clearance - 0.05, axis=1)

    # --- ground, road, sidewalks --------------------------------------------------------------------------------
    def ground_mesh(self, radius=100.0, cell=1.5):
        xy = self.route.xy[self.idx]
        lo, hi = xy.min(0) - radius, xy.max(0) + radius
        coarse = 12 * cell
        cx, cy = np.meshgrid(np.arange(lo[0], hi[0], coarse), np.arange(lo[1], hi[1], coarse), indexing='ij')
        tiles = np.stack([cx.ravel(), cy.ravel()], 1)
        d, _ = self.tree.query(tiles + coarse / 2, distance_upper_bound=radius + coarse)
        tiles = tiles[np.isfinite(d)]
        sub = (np.stack(np.meshgrid(np.arange(12), np.arange(12), indexing='ij'), -1).reshape(-1, 2)) * cell
        cells = np.round((tiles[:, None, :] + sub[None]).reshape(-1, 2) / cell).astype(np.int64)
        d, _ = self.tree.query((cells + 0.5) * cell, distance_upper_bound=radius)
        cells = cells[np.isfinite(d)]
        corner_keys = (cells[:, None, :] + np.array([[0, 0], [1, 0], [1, 1], [0, 1]])[None]).reshape(-1, 2)
        packed = (corner_keys[:, 0] << 32) + corner_keys[:, 1]          # one int64 key a grid corner
        unique, inverse = np.unique(packed, return_inverse=True)
        low = ((unique + (1 << 31)) & 0xFFFFFFFF) - (1 << 31)
        verts_xy = np.stack([(unique - low) >> 32, low], 1) * cell
        clearance = self.road_clearance(verts_xy)
        sidewalk = self.route.sidewalk[self.idx[self.tree.query(verts_xy)[1]]]
        fade = np.clip((clearance - sidewalk - 0.5) / 3.0, 0.0, 1.0)
        z = self.ground(verts_xy) + fade * self._bumps(verts_xy)
        verts = np.concatenate([verts_xy, z[:, None]], 1)
        quads = inverse.reshape(-1, 4)
        faces = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
        centre = verts[faces].mean(1)[:, :2]
        on_road = self.road_clearance(centre) < 0.3
        builder = self._builder
        builder.add(verts, faces[on_road], 'asphalt', per=len(faces), reflectivity=None)
        builder.add(verts, faces[~on_road], 'terrain', per=4)

    def _bumps(self, xy):
        if not hasattr(self, '_bump_params'):
            k = self.rng.uniform(2 * np.pi / 12.0, 2 * np.pi / 3.0, (6, 1)) * np.stack(
                [np.cos(a := self.rng.uniform(0, 2 * np.pi, 6)), np.sin(a)], 1)
            self._bump_params = (k, self.rng.uniform(0, 2 * np.pi, 6), self.rng.uniform(0.01, 0.05, 6))
        k, phase, amp = self._bump_params
        return np.einsum('nk,k->n', np.sin(np.einsum('nd,kd->nk', xy, k) + phase), amp)

    def road(self, s0, s1, style):
        r = self.route
        i = int(s0 / r.step)
        lanes, lw, half, walk = r.lanes[i], r.lane_width[i], r.road_half[i], r.sidewalk[i]
        w = 0.12
        if style == 'highway':
            self.slab_along('concrete', s0, s1, -0.3, 0.3, -0.1, 0.8)          # median barrier
        else:
            self.quads_along('marking', s0, s1, -w / 2, w / 2, 0.005, 0.005, solid=(3.0, 6.0))
        for side in (-1, 1):
            for k in range(1, lanes):
                self.quads_along('marking', s0, s1, side * (k * lw - w / 2), side * (k * lw + w / 2), 0.005, 0.005,
                                 solid=(3.0, 9.0))
            edge = side * lanes * lw
            self.quads_along('marking', s0, s1, edge - w / 2, edge + w / 2, 0.005, 0.005, ds=2.0)
            if walk > 0:
                curb = self.rng.uniform(0.1, 0.18)
                refl = self.rng.uniform(0.4, 0.6)
                self.quads_along('sidewalk', s0, s1, side * half, side * half, -0.05, curb, ds=1.0, refl=refl)
                self.quads_along('sidewalk', s0, s1, side * half, side * (half + walk), curb, curb, ds=1.0,
                                 refl=refl)

    def district(self, s0, s1, style):
        rng, r = self.rng, self.route
        i = int(s0 / r.step)
        half, walk = r.road_half[i], r.sidewalk[i]
        self.road(s0, s1, style)
        for side in (-1, 1):
            if style == 'urban':
                park = rng.uniform(0.5, 0.95)
                s = self.along(s0, s1, (5.0, 8.0), park)
                self.cars(s, side, np.full(len(s), half - 1.1))
                self.poles(self.along(s0, s1, (25.0, 40.0)), side, half + 0.5)
                s = self.along(s0, s1, (4.0, 15.0), 0.6)
                self.furniture(s, side, half + rng.uniform(0.3, max(0.4, walk - 1.0), len(s)))
                if rng.random() < 0.6:
                    s = self.along(s0, s1, (8.0, 15.0), 0.8)
                    self.trees(s, side, np.full(len(s), half + walk * 0.5), scale=0.8)
                s = self.along(s0, s1, (30.0, 90.0))
                self.signs(s, side, np.full(len(s), half + 0.4))
                self.buildings(s0, s1, side, half + walk, style)
            elif style == 'suburban':
                s = self.along(s0, s1, (6.0, 20.0), rng.uniform(0.2, 0.7))
                self.cars(s, side, np.full(len(s), half - 1.0))
                s = self.along(s0, s1, (3.0, 10.0), 0.7)
                self.bushes(s, side, half + walk + rng.uniform(1.0, 6.0, len(s)))
                s = self.along(s0, s1, (10.0, 30.0), 0.5)
                self.furniture(s, side, half + rng.uniform(0.2, max(0.3, walk - 0.5), len(s)))
                self.poles(self.along(s0, s1, (30.0, 50.0)), side, half + walk + 0.3, arm=rng.random() < 0.5)
                s = self.along(s0, s1, (6.0, 14.0), 0.6)
                self.trees(s, side, np.full(len(s), half + walk + rng.uniform(0.5, 2.0)))
                self.buildings(s0, s1, side, half + walk, style)
            elif style == 'highway':
                rail = side * (half + 0.5)
                self.slab_along('metal', s0, s1, rail, rail + side * 0.1, 0.45, 0.8)
                s = np.arange(s0, s1, 2.0)
                xy, _ = r.at(s, np.full(len(s), rail))
                self.parts.add('box', 'metal', centres=np.c_[xy, self.ground(xy) + 0.35],
                               sizes=np.tile([0.1, 0.1, 0.7], (len(s), 1)), yaws=np.zeros(len(s)))
                if rng.random() < 0.5:
                    wall = side * (half + rng.uniform(3.0, 7.0))
                    self.slab_along('concrete', s0, s1, wall, wall + side * 0.3, -0.3, rng.uniform(3.0, 5.0))
                else:
                    s = self.along(s0, s1, (5.0, 30.0), 0.7)
                    self.trees(s, side, half + rng.uniform(6.0, 40.0, len(s)))
                    s = self.along(s0, s1, (5.0, 25.0), 0.6)
                    self.bushes(s, side, half + rng.uniform(3.0, 30.0, len(s)))
                s = self.along(s0, s1, (80.0, 200.0))
                self.signs(s, side, np.full(len(s), half + 1.5))
            elif style == 'open':
                s = self.along(s0, s1, (4.0, 25.0), 0.6)
                self.trees(s, side, half + rng.uniform(3.0, 60.0, len(s)), scale=rng.uniform(0.8, 1.3))
                s = self.along(s0, s1, (3.0, 15.0), 0.7)
                self.bushes(s, side, half + rng.uniform(1.5, 40.0, len(s)))
                if rng.random() < 0.5:
                    edge = side * (half + rng.uniform(2.0, 5.0))
                    self.quads_along('fence', s0, s1, edge, edge, -0.1, rng.uniform(1.0, 1.5), ds=2.0)   # wire mesh
                self.poles(self.along(s0, s1, (35.0, 50.0)), side, half + rng.uniform(1.0, 3.0), (7.0, 10.0),
                           arm=False)
                if rng.random() < 0.4:
                    self.buildings(s0 + rng.uniform(0, 100), s1, side, half + rng.uniform(10.0, 30.0), 'suburban')
            else:  # walls: long feature-poor corridor
                wall = side * (half + walk)
                self.slab_along('concrete', s0, s1, wall, wall + side * 0.4, -0.3, rng.uniform(2.5, 6.0))
                if rng.random() < 0.5:
                    self.poles(self.along(s0, s1, (60.0, 120.0)), side, half + 0.4)

    def build(self):
        self._builder = mesh.MeshBuilder(self.rng)
        self.ground_mesh()
        starts = np.append(self.route.district_starts, self.route.length)
        for lo, hi in zip(starts[:-1], starts[1:]):
            lo, hi = max(lo, self.s_lo), min(hi, self.s_hi)
            if hi - lo < 1.0:
                continue
            style = STYLE_NAMES[self.route.style[int(lo / self.route.step)]]
            self.district(lo, hi, style)
        self.parts.emit(self._builder)
        return self._builder.build()


def build_scene(route, terrain, rng, s_range=(0.0, np.inf)):
    """Mesh of the scene around route samples with arc length in s_range (see module docstring)."""
    return SceneBuilder(route, terrain, rng, s_range).build()
