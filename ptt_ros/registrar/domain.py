"""The calibration's domain: how small a scan, and how narrow a view, the calibration saw. A scan much smaller than
every scan the calibration was fitted on (a room, an RGB-D fragment), or one that sees a much narrower sector of the
horizon (a solid-state sensor's 70 deg), is rejected with its own reason instead of accepted with a probability
fitted on 360 deg street scans, where it means nothing.

Only lower bounds, on the scan's extent (the median horizontal distance of its preprocessed points from the sensor,
in the units of the Registrar's scale) and its coverage (the horizon its points see, without its widest gap): a map tile
or a denser sensor is larger, not outside what a street scan looks like to the network, and a point count would
change with the user's own preprocessing settings.
"""
from dataclasses import dataclass

import numpy as np


SECTORS = 360   # 1 deg azimuth bins of scan_coverage


def scan_coverage(points: np.ndarray) -> float:
    """The share of the horizon the points (N, 3) see around their origin: 1 minus the widest arc of 1 deg bins
    that each hold under a fifth of an even share of the points (at any heading the same, to a degree)."""
    if not len(points):
        return 0.0
    sector = ((np.arctan2(points[:, 1], points[:, 0]) + np.pi) * (SECTORS / (2 * np.pi))).astype(int) % SECTORS
    empty = np.bincount(sector, minlength=SECTORS) < 0.2 * len(points) / SECTORS
    if not empty.any():
        return 1.0
    if empty.all():
        return 0.0
    start = int(np.argmin(empty))            # a filled bin: no empty arc wraps past the rolled array's ends
    runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], np.roll(empty, -start), [0]]).astype(int))))
    return 1.0 - float(runs[::2].max()) / SECTORS


def scan_extent(points: np.ndarray) -> float:
    """The median horizontal range (m) of preprocessed points (N, 3); 0 for none."""
    if not len(points):
        return 0.0
    return float(np.median(np.hypot(points[:, 0], points[:, 1])))


@dataclass(frozen=True)
class Domain:
    """The smallest median range (m) and horizon coverage among the scans a calibration was fitted on (coverage 0:
    a calibration file from before it was measured)."""
    min_range: float
    min_coverage: float = 0.0

    @classmethod
    def fitted(cls, scans) -> 'Domain':
        """From preprocessed scans [(N, 3)]."""
        return cls(min(scan_extent(p) for p in scans), min(scan_coverage(p) for p in scans))

    def outside(self, extent: float, margin: float, which: str, coverage: float = 1.0) -> str:
        """'' when a scan of scan_extent() `extent` (m) reaches at least 1 / margin of the domain's smallest, and
        its scan_coverage() at least 1 / margin of the domain's, else why not; which: 'source' or 'target'.
        margin 0: never outside."""
        if margin <= 0:
            return ''
        if extent < self.min_range / margin:
            return (f'the {which} scan is smaller than the calibration\'s: median range {extent:.1f} m (calibrated on '
                    f'scans of at least {self.min_range:.1f} m; gates.domain_margin {margin:g})')
        if coverage < self.min_coverage / margin:
            return (f'the {which} scan sees {coverage:.0%} of the horizon around its origin (calibrated on scans '
                    f'that see at least {self.min_coverage:.0%}; gates.domain_margin {margin:g})')
        return ''
