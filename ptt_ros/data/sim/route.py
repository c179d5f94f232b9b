"""The road a simulated vehicle drives: a centreline with districts of one street style each, and the terrain.

The centreline is sampled every `Route.step` metres: xy (P, 2), heading (P,), curvature (P,), style index (P,),
road half-width (P,) (lanes + parking/shoulder, one side), sidewalk width (P,).
"""
from dataclasses import dataclass

import numpy as np

# Street styles: lanes per direction, lane width, parking lane / shoulder, sidewalk width range, cruise speed range
# (m/s), tight-turn radius range (intersections), gentle-curve radius range, P(turn at a block end), P(stop there).
STYLES = {
    'urban': dict(lanes=(1, 2), lane_width=3.2, parking=2.2, sidewalk=(2.5, 4.5), speed=(6.0, 12.0),
                  turn_radius=(9.0, 16.0), curve_radius=(80.0, 300.0), block=(60.0, 160.0), turn_prob=0.5,
                  stop_prob=0.35),
    'suburban': dict(lanes=(1, 1), lane_width=3.0, parking=2.0, sidewalk=(1.5, 2.5), speed=(6.0, 13.0),
                     turn_radius=(8.0, 14.0), curve_radius=(60.0, 250.0), block=(80.0, 200.0), turn_prob=0.4,
                     stop_prob=0.25),
    'highway': dict(lanes=(2, 3), lane_width=3.7, parking=2.5, sidewalk=(0.0, 0.0), speed=(17.0, 20.0),
                    turn_radius=(400.0, 800.0), curve_radius=(400.0, 1200.0), block=(200.0, 500.0), turn_prob=0.0,
                    stop_prob=0.0),
    'open': dict(lanes=(1, 1), lane_width=3.3, parking=1.0, sidewalk=(0.0, 0.0), speed=(10.0, 18.0),
                 turn_radius=(12.0, 25.0), curve_radius=(60.0, 400.0), block=(100.0, 300.0), turn_prob=0.15,
                 stop_prob=0.1),
    'walls': dict(lanes=(1, 2), lane_width=3.5, parking=1.0, sidewalk=(0.8, 2.0), speed=(8.0, 15.0),
                  turn_radius=(15.0, 30.0), curve_radius=(200.0, 800.0), block=(150.0, 400.0), turn_prob=0.1,
                  stop_prob=0.0),
}
STYLE_NAMES = tuple(STYLES)
# Dirichlet concentration of each style in a seed's mix: mostly streets, sometimes highway/open, rarely walls.
STYLE_PRIOR = {'urban': 1.0, 'suburban': 1.0, 'highway': 0.5, 'open': 0.5, 'walls': 0.3}


class Terrain:
    """Gentle hills: z = sum of a few long-wavelength sinusoids (seeded). `height(xy)` (N, 2) -> (N,).

    (einsum, not @: numpy's threaded BLAS is ~100x slower for these thin shapes once open3d is loaded.)
    """

    def __init__(self, rng, amplitude=None):
        amplitude = rng.uniform(0.3, 2.5) if amplitude is None else amplitude
        n = 4
        self.wavelengths = rng.uniform(80.0, 400.0, n)
        angle = rng.uniform(0, 2 * np.pi, n)
        self.k = (2 * np.pi / self.wavelengths)[:, None] * np.stack([np.cos(angle), np.sin(angle)], 1)
        self.phase = rng.uniform(0, 2 * np.pi, n)
        self.amp = amplitude * rng.dirichlet(np.ones(n))

    def height(self, xy):
        xy = np.asarray(xy, dtype=np.float64)
        return np.einsum('nk,k->n', np.sin(np.einsum('nd,kd->nk', xy, self.k) + self.phase), self.amp)

    def gradient(self, xy):
        """(N, 2) dz/dx, dz/dy."""
        xy = np.asarray(xy, dtype=np.float64)
        return np.einsum('nk,kd->nd', np.cos(np.einsum('nd,kd->nk', xy, self.k) + self.phase) * self.amp, self.k)


@dataclass
class Route:
    step: float
    xy: np.ndarray
    heading: np.ndarray
    curvature: np.ndarray
    style: np.ndarray
    lanes: np.ndarray
    lane_width: np.ndarray
    road_half: np.ndarray
    sidewalk: np.ndarray
    speed_limit: np.ndarray
    stops: list           # [(s, dwell seconds)]
    district_starts: np.ndarray

    @property
    def s(self):
        return self.step * np.arange(len(self.xy))

    @property
    def length(self):
        return self.step * (len(self.xy) - 1)

    def normal(self):
        """(P, 2) unit left normals."""
        return np.stack([-np.sin(self.heading), np.cos(self.heading)], 1)

    def at(self, s, lateral=0.0):
        """Points at arc lengths s (K,) and lateral offsets (K,) (left positive) -> xy (K, 2), heading (K,)."""
        s = np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length)
        grid = self.s
        x, y = np.interp(s, grid, self.xy[:, 0]), np.interp(s, grid, self.xy[:, 1])
        heading = np.interp(s, grid, self.heading)
        lateral = np.asarray(lateral, dtype=np.float64)
        return np.stack([x - lateral * np.sin(heading), y + lateral * np.cos(heading)], -1), heading

    def value(self, s, array):
        """Per-sample `array` at arc lengths s (nearest sample)."""
        idx = np.clip(np.round(np.asarray(s) / self.step).astype(int), 0, len(self.xy) - 1)
        return array[idx]


def _smooth(values, window):
    if window <= 1:
        return values
    kernel = np.ones(window) / window
    padded = np.pad(values, (window // 2, window - 1 - window // 2), mode='edge')
    return np.convolve(padded, kernel, mode='valid')


def make_route(rng, length, step=0.5, style_weights=None, styles=None):
    """A seeded route at least `length` metres long: districts (250-600 m) of one style, blocks, turns and curves.

    style_weights: (len(STYLES),) probabilities (default: drawn per seed, so a seed favours one or two styles);
    styles: restrict to these style names.
    """
    allowed = list(STYLE_NAMES if styles is None else styles)
    if style_weights is None:
        style_weights = rng.dirichlet([STYLE_PRIOR[name] for name in allowed])
    style_weights = np.asarray(style_weights, dtype=np.float64)
    style_weights = style_weights / style_weights.sum()
    kappa, style_idx, lanes, speed, stops, district_starts = [], [], [], [], [], []
    total = 0.0
    while total < length:
        name = allowed[rng.choice(len(allowed), p=style_weights)]
        cfg = STYLES[name]
        district_len = rng.uniform(250.0, 600.0)
        district_starts.append(total)
        n_lanes = int(rng.integers(cfg['lanes'][0], cfg['lanes'][1] + 1))
        done = 0.0
        while done < district_len:
            block = rng.uniform(*cfg['block'])
            cruise = rng.uniform(*cfg['speed'])
            pieces = [(block, 0.0, cruise)]
            if rng.random() < 0.35:                    # a gentle curve inside the block
                radius = rng.uniform(*cfg['curve_radius'])
                angle = np.radians(rng.uniform(8.0, 45.0)) * rng.choice([-1, 1])
                pieces.append((abs(angle) * radius, np.sign(angle) / radius, cruise))
            if rng.random() < cfg['turn_prob']:         # a 90-degree turn at the block end
                if rng.random() < cfg['stop_prob']:
                    stops.append((total + done + sum(p[0] for p in pieces) - 4.0, rng.uniform(1.0, 5.0)))
                radius = rng.uniform(*cfg['turn_radius'])
                angle = np.radians(rng.uniform(75.0, 100.0)) * rng.choice([-1, 1])
                pieces.append((abs(angle) * radius, np.sign(angle) / radius, min(cruise, np.sqrt(2.0 * radius))))
            for piece_len, k, v in pieces:
                n = max(1, int(round(piece_len / step)))
                kappa.append(np.full(n, k))
                speed.append(np.full(n, v))
                style_idx.append(np.full(n, STYLE_NAMES.index(name)))
                lanes.append(np.full(n, n_lanes))
                done += n * step
        total += done
    kappa = _smooth(np.concatenate(kappa), int(8.0 / step))
    style_idx = np.concatenate(style_idx)
    lanes = np.concatenate(lanes)
    heading = np.concatenate([[0.0], np.cumsum(kappa[:-1] * step)]) + rng.uniform(-np.pi, np.pi)
    xy = np.concatenate([[[0.0, 0.0]], np.cumsum(step * np.stack([np.cos(heading[:-1]), np.sin(heading[:-1])], 1),
                                                  0)])
    lane_width = np.array([STYLES[STYLE_NAMES[i]]['lane_width'] for i in range(len(STYLE_NAMES))])[style_idx]
    parking = np.array([STYLES[STYLE_NAMES[i]]['parking'] for i in range(len(STYLE_NAMES))])[style_idx]
    district_sidewalk = {}
    sidewalk = np.zeros(len(style_idx))
    bounds = np.searchsorted(step * np.arange(len(style_idx)), np.append(district_starts, np.inf))
    for d in range(len(district_starts)):
        lo, hi = bounds[d], bounds[d + 1]
        cfg = STYLES[STYLE_NAMES[style_idx[lo]]]
        district_sidewalk[d] = rng.uniform(*cfg['sidewalk'])
        sidewalk[lo:hi] = district_sidewalk[d]
    speed = np.minimum(np.concatenate(speed), np.sqrt(2.0 / np.maximum(np.abs(kappa), 1e-6)))
    return Route(step=step, xy=xy, heading=heading, curvature=kappa, style=style_idx, lanes=lanes,
                 lane_width=lane_width, road_half=lanes * lane_width + parking, sidewalk=sidewalk,
                 speed_limit=speed, stops=stops, district_starts=np.asarray(district_starts))
