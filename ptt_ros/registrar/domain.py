"""The calibration's domain: how small a scan the calibration saw. A scan much smaller than every scan the
calibration was fitted on (a room, an RGB-D fragment, where the street-fitted probability means nothing) is
rejected with its own reason instead of accepted with a street-scan probability.

Only lower bounds: a map tile or a denser sensor is larger, not outside what a street scan looks like to the
network. Extent: the median horizontal distance of the preprocessed points from the sensor; size: their count.
"""
from dataclasses import dataclass

import numpy as np


def scan_extent(points: np.ndarray):
    """(median horizontal range (m), point count) of preprocessed points (N, 3)."""
    if not len(points):
        return 0.0, 0
    return float(np.median(np.hypot(points[:, 0], points[:, 1]))), int(len(points))


@dataclass(frozen=True)
class Domain:
    """The smallest median range (m) and point count among the scans a calibration was fitted on."""
    min_range: float
    min_points: int

    @classmethod
    def fitted(cls, scans) -> 'Domain':
        """From preprocessed scans [(N, 3)]."""
        extents = [scan_extent(p) for p in scans]
        return cls(min(r for r, _ in extents), min(n for _, n in extents))

    def outside(self, points: np.ndarray, margin: float, which: str) -> str:
        """'' when a preprocessed scan (N, 3) is within `margin` times of the domain's lower bounds, else why not;
        which: 'source' or 'target'. margin 0: never outside."""
        if margin <= 0:
            return ''
        extent, count = scan_extent(points)
        if extent < self.min_range / margin or count < self.min_points / margin:
            return (f'the {which} scan is smaller than the calibration\'s: median range {extent:.1f} m, {count} '
                    f'points (calibrated on scans of at least {self.min_range:.1f} m and {self.min_points} points; '
                    f'gates.domain_margin {margin:g})')
        return ''
