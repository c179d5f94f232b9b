"""Street objects of a simulated scene: parked cars, trees, bushes, poles, signs, street furniture (a mixin of
SceneBuilder, whose helpers and `parts` it uses)."""
import numpy as np


class StreetObjects:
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
