"""The calibration's domain: how small a scan the calibration saw. A scan much smaller than every scan the
calibration was fitted on (a room, an RGB-D fragment, where the street-fitted probability means nothing) is
rejected with its own reason instead of accepted with a street-scan probability.

Only a lower bound, and only on the scan's extent (the median horizontal distance of its preprocessed points from
the sensor): a map tile or a denser sensor is larger, not outside what a street scan looks like to the network, and
a point count would change with the user's own preprocessing settings.
"""
from dataclasses import dataclass

import numpy as np


def scan_extent(points: np.ndarray) -> float:
    """The median horizontal range (m) of preprocessed points (N, 3); 0 for none."""
    if not len(points):
        return 0.0
    return float(np.median(np.hypot(points[:, 0], points[:, 1])))


@dataclass(frozen=True)
class Domain:
    """The smallest median range (m) among the scans a calibration was fitted on."""
    min_range: float

    @classmethod
    def fitted(cls, scans) -> 'Domain':
        """From preprocessed scans [(N, 3)]."""
        return cls(min(scan_extent(p) for p in scans))

    def outside(self, extent: float, margin: float, which: str) -> str:
        """'' when a scan of scan_extent() `extent` (m) reaches at least 1 / margin of the domain's smallest, else
        why not; which: 'source' or 'target'. margin 0: never outside."""
        if margin <= 0:
            return ''
        if extent < self.min_range / margin:
            return (f'the {which} scan is smaller than the calibration\'s: median range {extent:.1f} m (calibrated on '
                    f'scans of at least {self.min_range:.1f} m; gates.domain_margin {margin:g})')
        return ''
