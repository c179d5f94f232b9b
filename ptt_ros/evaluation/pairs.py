"""Which frames are evaluated: a chain of frames, each pair being (previous chain frame = target, next = source).

`--pairs consecutive` uses every frame; `K` every K-th frame; `10m` (any distance in metres) the next frame whose
ground-truth position is at least that far from the previous chain frame (as FCGF/GeoTransformer build KITTI
pairs, but chained so that the pairs also form a trajectory). Selection is online: one frame at a time.
"""
import re
from dataclasses import dataclass

import numpy as np

from ptt_ros.errors import UserError


@dataclass(frozen=True)
class PairSpec:
    kind: str      # 'every' (value = K frames) or 'distance' (value = metres)
    value: float
    text: str

    def describe(self):
        if self.kind == 'every':
            return 'consecutive frames' if self.value == 1 else f'every {int(self.value)}th frame'
        return f'next frame at least {self.value:g} m (ground truth) from the previous one'


def parse_pairs(text):
    """'consecutive' | 'K' (int >= 1) | '<metres>m' -> PairSpec."""
    text = str(text).strip()
    if text == 'consecutive':
        return PairSpec('every', 1, text)
    if re.fullmatch(r'\d+', text) and int(text) >= 1:
        return PairSpec('every', int(text), text)
    match = re.fullmatch(r'(\d+(?:\.\d*)?|\.\d+)\s*m', text)
    if match and float(match.group(1)) > 0:
        return PairSpec('distance', float(match.group(1)), text)
    raise UserError(f'--pairs {text!r}: expected consecutive, a frame step K (e.g. 5) or a distance (e.g. 10m)')


class ChainSelector:
    """Feed frames in order with `keep(index, gt_pose)`; True when the frame joins the chain."""

    def __init__(self, spec):
        self.spec = spec
        self._last_index = None
        self._last_position = None

    def keep(self, index, gt_pose):
        position = np.asarray(gt_pose)[:3, 3]
        if self._last_index is None:
            chosen = True
        elif self.spec.kind == 'every':
            chosen = index - self._last_index >= self.spec.value
        else:
            chosen = np.linalg.norm(position - self._last_position) >= self.spec.value
        if chosen:
            self._last_index, self._last_position = index, position
        return chosen
