"""Procedural street scenes along a Route: terrain, road with markings, sidewalks with curbs, buildings with facade
relief, houses, parked cars, poles, signs, trees, hedges, fences, walls, guard rails.

`build_scene(route, terrain, rng, s_range)` -> vertices (V, 3) float32, triangles (T, 3) uint32, material (T,) uint8,
reflectivity (T,) float32, all in the world frame of the route.
"""
from collections import defaultdict

import numpy as np
from scipy.spatial import cKDTree

import ptt_ros.data.sim.mesh as mesh
from ptt_ros.data.sim.route import STYLE_NAMES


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


class SceneBuilder:
    """Places everything along route samples with s in s_range; objects never stand on any part of the road."""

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

    # --- objects ------------------------------------------------------------------------------------------------
    def box_local(self, material, xy, t, n, side, u, v, z, su, sv, sz, heading, refl=None):
        """Boxes in object frames: u along the road, v away from it (side-aware), z up from z (absolute)."""
        centre = xy + u[:, None] * t + (side * v)[:, None] * n
        self.parts.add('box', material, refl=refl, centres=np.concatenate([centre, z[:, None]], 1),
                       sizes=np.stack([su, sv, sz], 1), yaws=heading)

    def cars(self, s, side, lateral):
        rng, k = self.rng, len(s)
        lateral = np.broadcast_to(np.asarray(lateral, dtype=np.float64), np.shape(s)).copy()
        if k == 0:
            return
        length = rng.uniform(3.8, 5.0, k)
        width = rng.uniform(1.7, 2.0, k)
        van = rng.random(k) < 0.12
        length[van] = rng.uniform(5.0, 7.0, van.sum())
        width[van] = rng.uniform(2.0, 2.4, van.sum())
        keep = self.accept(s, side, lateral - width / 2, length / 2, width, -3.0)
        s, lateral, length, width, van = s[keep], lateral[keep], length[keep], width[keep], van[keep]
        k = len(s)
        xy, t, n, heading = self.frame(s, side * lateral)
        heading = heading + rng.normal(0, np.radians(2.0), k) + np.pi * (rng.random(k) < 0.3)
        t = np.stack([np.cos(heading), np.sin(heading)], -1)
        n = np.stack([-t[:, 1], t[:, 0]], -1)
        g = self.ground(xy)
        body_h = np.where(van, rng.uniform(1.6, 2.2, k), rng.uniform(0.6, 0.8, k))
        refl = rng.uniform(0.1, 0.9, k)
        zero = np.zeros(k)
        self.box_local('car', xy, t, n, 1, zero, zero, g + 0.3 + body_h / 2, length, width, body_h, heading, refl)
        cabin = ~van
        c_len = length[cabin] * rng.uniform(0.45, 0.6, cabin.sum())
        c_h = rng.uniform(0.45, 0.65, cabin.sum())
        self.box_local('glass', xy[cabin], t[cabin], n[cabin], 1, -0.05 * length[cabin], zero[cabin],
                       g[cabin] + 0.3 + body_h[cabin] + c_h / 2, c_len, width[cabin] - 0.2, c_h, heading[cabin])
        for fu in (-0.33, 0.33):
            for fv in (-1, 1):
                self.box_local('car', xy, t, n, 1, fu * length, fv * (width / 2 - 0.12), g + 0.3,
                               np.full(k, 0.62), np.full(k, 0.22), np.full(k, 0.6), heading, np.full(k, 0.1))

    def trees(self, s, side, lateral, scale=1.0):
        rng, k = self.rng, len(s)
        lateral = np.broadcast_to(np.asarray(lateral, dtype=np.float64), np.shape(s)).copy()
        if k == 0:
            return
        s = s + rng.uniform(-1, 1, k)
        lateral = lateral + rng.uniform(-0.3, 0.3, k)
        radius = rng.uniform(1.2, 3.5, k) * scale
        keep = self.accept(s, side, lateral, np.full(k, 0.3), np.full(k, 0.3), 0.0)
        s, lateral, radius = s[keep], lateral[keep], radius[keep]
        k = len(s)
        xy, _, _, _ = self.frame(s, side * lateral)
        g = self.ground(xy)
        trunk_h = rng.uniform(1.5, 3.5, k) * scale
        self.parts.add('prism', 'facade', refl=rng.uniform(0.3, 0.5, k), bases=np.c_[xy, g - 0.2],
                       radii=rng.uniform(0.1, 0.3, k) * scale, heights=trunk_h + 0.2 + radius)
        n_blobs = rng.integers(1, 4, k)
        owner = np.repeat(np.arange(k), n_blobs)
        m = len(owner)
        r = radius[owner][:, None] * rng.uniform(0.6, 1.0, (m, 3)) * [1, 1, rng.uniform(0.8, 1.3)]
        offset = rng.normal(0, 0.35, (m, 2)) * radius[owner][:, None]
        centre = np.c_[xy[owner] + offset, g[owner] + trunk_h[owner] + r[:, 2] * 0.9]
        self.parts.add('blob', 'vegetation', centres=centre, radii=r)

    def placed(self, s, side, lateral, half_u, depth):
        """Objects of one footprint (+-half_u along the road, depth outward) at arcs s (K,) and offsets lateral that
        clear the road -> their frames (xy, t, n, heading), or None when none is asked for."""
        lateral = np.broadcast_to(np.asarray(lateral, dtype=np.float64), np.shape(s)).copy()
        k = len(s)
        if k == 0:
            return None
        keep = self.accept(s, side, lateral, np.full(k, half_u), np.full(k, depth), 0.0)
        return self.frame(s[keep], side * lateral[keep])

    def bushes(self, s, side, lateral):
        rng = self.rng
        placed = self.placed(s, side, lateral, 0.8, 0.8)
        if placed is None:
            return
        xy = placed[0]
        r = rng.uniform(0.4, 1.3, (len(xy), 3))
        r[:, 2] *= 0.7
        self.parts.add('blob', 'vegetation', centres=np.c_[xy, self.ground(xy) + r[:, 2] * 0.6], radii=r)

    def poles(self, s, side, lateral, height=(5.0, 9.0), arm=True):
        rng = self.rng
        placed = self.placed(s, side, lateral, 0.2, 0.2)
        if placed is None:
            return
        xy, t, n, heading = placed
        k = len(xy)
        g = self.ground(xy)
        h = rng.uniform(*height, k)
        self.parts.add('prism', 'metal', bases=np.c_[xy, g - 0.2], radii=rng.uniform(0.08, 0.15, k), heights=h + 0.2)
        if arm:
            arm_len = rng.uniform(1.2, 2.5, k)
            zero = np.zeros(k)
            self.box_local('metal', xy, t, n, side, zero, -arm_len / 2, g + h - 0.1, np.full(k, 0.12), arm_len,
                           np.full(k, 0.12), heading)
            self.box_local('metal', xy, t, n, side, zero, -arm_len, g + h - 0.25, np.full(k, 0.35), np.full(k, 0.6),
                           np.full(k, 0.2), heading)

    def signs(self, s, side, lateral):
        rng = self.rng
        placed = self.placed(s, side, lateral, 0.5, 0.1)
        if placed is None:
            return
        xy, t, n, heading = placed
        k = len(xy)
        g = self.ground(xy)
        h = rng.uniform(2.2, 3.0, k)
        self.parts.add('prism', 'metal', bases=np.c_[xy, g - 0.1], radii=np.full(k, 0.04), heights=h + 0.1)
        size = rng.uniform(0.6, 1.0, k)
        zero = np.zeros(k)
        self.box_local('sign', xy, t, n, side, zero, zero, g + h, np.full(k, 0.04), size, size, heading)

    FURNITURE = np.array([[0.6, 0.6, 1.0], [0.15, 0.15, 0.9], [0.9, 0.5, 1.4], [1.8, 0.5, 0.5], [2.0, 0.6, 1.0],
                          [1.2, 1.2, 2.4]])    # bin, bollard, utility box, bench, bike rack, kiosk

    def furniture(self, s, side, lateral):
        """Small street furniture boxes on the sidewalk."""
        rng, k = self.rng, len(s)
        if k == 0:
            return
        lateral = np.broadcast_to(np.asarray(lateral, dtype=np.float64), np.shape(s)).copy()
        size = self.FURNITURE[rng.integers(0, len(self.FURNITURE), k)] * rng.uniform(0.8, 1.2, (k, 1))
        keep = self.accept(s, side, lateral, size[:, 0] / 2, size[:, 1], 0.0)
        s, lateral, size = s[keep], lateral[keep], size[keep]
        k = len(s)
        xy, t, n, heading = self.frame(s, side * lateral)
        zero = np.zeros(k)
        material = 'metal' if rng.random() < 0.5 else 'concrete'
        self.box_local(material, xy, t, n, side, zero, size[:, 1] / 2, self.ground(xy) + size[:, 2] / 2 + 0.1,
                       size[:, 0], size[:, 1], size[:, 2], heading)

    def buildings(self, s0, s1, side, front, style):
        """Rows of buildings (urban: contiguous facades with relief; suburban: houses with gable roofs)."""
        rng = self.rng
        urban = style == 'urban'
        s = s0
        while s < s1:
            width = rng.uniform(8.0, 30.0) if urban else rng.uniform(8.0, 14.0)
            gap = (0.0 if rng.random() < 0.7 else rng.uniform(3.0, 15.0)) if urban else rng.uniform(6.0, 20.0)
            centre = s + width / 2
            s += width + gap
            if centre > s1:
                break
            setback = rng.uniform(0.0, 1.5) if urban else rng.uniform(3.0, 9.0)
            depth = rng.uniform(10.0, 20.0) if urban else rng.uniform(7.0, 11.0)
            lateral = front + setback
            if not self.accept(np.array([centre]), side, np.array([lateral]), np.array([width / 2]),
                               np.array([depth]), front - self._road_half(centre))[0]:
                continue
            if urban:
                self._facade_building(centre, side, lateral, width, depth)
            else:
                self._house(centre, side, lateral, width, depth, front)

    def _road_half(self, s):
        return float(self.route.value(s, self.route.road_half))

    def _facade_building(self, centre, side, lateral, width, depth):
        rng = self.rng
        xy, t, n, heading = self.frame(np.array([centre]), side * lateral)
        corners = xy + np.array([[-1, 0], [1, 0], [-1, 1], [1, 1]]) @ np.stack([t[0] * width / 2, side * n[0] * depth])
        base = self.ground(corners).min() - 0.3
        height = rng.uniform(6.0, 28.0)
        floor = rng.uniform(2.8, 3.6)
        bay = rng.uniform(3.0, 6.0)
        colour = rng.uniform(0.3, 0.75)
        one = lambda v: np.atleast_1d(np.asarray(v, dtype=np.float64))
        ground_z = base + 0.3

        def box(material, u, v, z, su, sv, sz, refl=None):
            u, v, z, su, sv, sz = np.broadcast_arrays(one(u), one(v), one(z), one(su), one(sv), one(sz))
            k = len(u)
            self.box_local(material, np.repeat(xy, k, 0), np.repeat(t, k, 0), np.repeat(n, k, 0), side, u, v, z,
                           su, sv, sz, np.repeat(heading, k), refl)
        box('facade', 0.0, depth / 2, base + (height + 0.3) / 2, width, depth, height + 0.3, colour)
        n_bays = max(1, int(width / bay))
        bay = width / n_bays
        bay_u = -width / 2 + bay * (np.arange(n_bays) + 0.5)
        floors = np.arange(1, max(2, int(height / floor)))
        if rng.random() < 0.6:                                    # pilasters
            pu = -width / 2 + bay * np.arange(n_bays + 1)
            p = rng.uniform(0.15, 0.35)
            box('facade', pu, -p / 2, ground_z + height / 2, rng.uniform(0.3, 0.6), p, height, colour * 1.1)
        if rng.random() < 0.5:                                    # floor bands
            box('facade', 0.0, -0.1, ground_z + floors * floor, width, 0.2, 0.25, colour * 0.9)
        ww, wh = rng.uniform(0.9, min(1.8, bay - 0.6)), rng.uniform(1.2, 1.8)
        fu, ff = np.meshgrid(bay_u, floors, indexing='ij')
        box('glass', fu.ravel(), -0.03, ground_z + ff.ravel() * floor + floor * 0.45, ww, 0.06, wh)
        if rng.random() < 0.5:                                    # shop windows
            box('glass', bay_u, -0.03, ground_z + 1.5, bay - 0.8, 0.06, 2.4)
        if rng.random() < 0.4 and len(floors) > 1:                # balconies
            pick = rng.random(fu.size) < 0.5
            bu, bf = fu.ravel()[pick], ff.ravel()[pick]
            bw, bd = min(bay - 0.4, rng.uniform(2.0, 3.5)), rng.uniform(0.9, 1.5)
            box('concrete', bu, -bd / 2, ground_z + bf * floor, bw, bd, 0.18)
            box('fence', bu, -bd, ground_z + bf * floor + 0.55, bw, 0.05, 1.0)

    def _house(self, centre, side, lateral, width, depth, front):
        rng = self.rng
        xy, t, n, heading = self.frame(np.array([centre]), side * lateral)
        mid = xy + side * n * depth / 2
        base = self.ground(mid)[0] - 0.3
        height = rng.uniform(2.8, 6.0)
        colour = rng.uniform(0.3, 0.75)
        yaw = heading + (np.pi / 2 if rng.random() < 0.3 else 0.0)
        size = np.array([[width, depth, height + 0.3]]) if yaw[0] == heading[0] else np.array(
            [[depth, width, height + 0.3]])
        self.parts.add('box', 'facade', refl=colour, centres=np.c_[mid, [base + (height + 0.3) / 2]], sizes=size,
                       yaws=yaw)
        roof = size.copy()
        roof[0, :2] += 0.6
        roof[0, 2] = rng.uniform(1.5, 3.5)
        self.parts.add('gable', 'facade', refl=rng.uniform(0.15, 0.5), centres=np.c_[mid, [base + height + 0.3]],
                       sizes=roof, yaws=yaw)
        k = rng.integers(2, 5)
        u = np.linspace(-width / 2 + 1.5, width / 2 - 1.5, k)
        self.box_local('glass', np.repeat(xy, k, 0), np.repeat(t, k, 0), np.repeat(n, k, 0), side, u,
                       np.full(k, -0.03), np.full(k, base + 0.3 + 1.6), np.full(k, 1.2), np.full(k, 0.06),
                       np.full(k, 1.3), np.repeat(heading, k))
        # front boundary: hedge or fence with a gap for the drive, a yard tree, a car on the drive
        s0, s1 = centre - width / 2 - 2, centre + width / 2 + 2
        edge = side * (front + 0.5)
        kind = rng.random()
        if kind < 0.4:
            h = rng.uniform(0.8, 1.8)
            self.slab_along('vegetation', s0, centre - 1.5, edge, edge + side * rng.uniform(0.5, 1.0), -0.1, h)
        elif kind < 0.7:
            self.quads_along('fence', s0, centre - 1.5, edge, edge, -0.1, rng.uniform(1.0, 1.6), ds=2.0)
        if rng.random() < 0.7:
            self.trees(np.array([centre + rng.uniform(-width / 2, width / 2)]), side,
                       np.array([lateral - rng.uniform(1.5, 3.0)]) if lateral - front > 4.5 else
                       np.array([lateral + depth + 3.0]))
        if rng.random() < 0.4 and lateral - front > 5.5:
            self.cars(np.array([centre + 0.35 * width]), side, np.array([front + 3.0]))

    # --- styles -------------------------------------------------------------------------------------------------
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
