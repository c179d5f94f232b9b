"""Buildings of a simulated scene: urban facades with relief and suburban houses with gable roofs (a mixin of
SceneBuilder, whose helpers and `parts` it uses)."""
import numpy as np


class Buildings:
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
