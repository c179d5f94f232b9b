"""Registering a scan to a target far larger than one scan (a map tile), with the Registrar as it is.

The Registrar crops each cloud around its own origin (preprocess.max_range) and caps its points, as suits a scan
seen from its sensor. A map tile is neither centred nor scan-sized, so it is framed first:
- with a guess: cropped to the points that can overlap the source (its reach plus a margin, around the guessed
  position) and centred there, so that the crop looks like a scan taken at the guess;
- without one, where more than TILE_SHARE of it lies beyond the Registrar's range crop around its origin: centred
  on the tile and prepared with a range and a cap that hold all of it, then searched at every heading
  (Registrar.register_global).
A target that already fits (every point within the source's reach of the guess; without a guess, nearly every
point within the range crop) is passed through unchanged.
"""
import time
from dataclasses import dataclass

import numpy as np

from ptt_ros.geometry import transform_points

CROP_MARGIN = 20.0        # m beyond the source's reach still kept around the guess (guess error, map edge)
TILE_SHARE = 0.05         # a target with more of its points beyond the range crop is a map tile
TILE_POINTS = 150_000     # cap on a whole tile's preprocessed points (a scan's is preprocess.max_points)
# measured (README, "A map as the target"): whole tiles up to 200 m across registered, 300 m and more did not
TILE_RELIABLE_RADIUS = 150.0


@dataclass
class TargetFrame:
    """How the target was framed. mode: 'scan' (as given), 'crop' (around the guess) or 'tile' (the whole map
    tile, global). offset (4, 4): target frame -> the frame it was registered in (a translation)."""
    mode: str
    points: np.ndarray
    offset: np.ndarray
    radius: float          # m: the crop's radius ('crop') or the tile's ('tile'); 0 for 'scan'
    total: int             # target points before cropping

    def describe(self) -> str:
        if self.mode == 'crop':
            return (f'map target: {len(self.points)} of {self.total} points within {self.radius:.0f} m of the '
                    f'guess')
        if self.mode == 'tile':
            note = f'map target: the whole tile ({self.total} points, {self.radius:.0f} m around its centre), global'
            if self.radius > TILE_RELIABLE_RADIUS:
                note += '; tiles this large rarely register without a guess: give --initial'
            return note
        return ''


def reach(points, max_range) -> float:
    """How far (m, horizontally) the source reaches from its sensor, within the Registrar's range crop."""
    return min(float(np.sqrt(np.max(np.einsum('ij,ij->i', points[:, :2], points[:, :2])))), float(max_range))


def frame_target(source, target, initial, max_range, margin=CROP_MARGIN) -> TargetFrame:
    """TargetFrame for registering `source` to `target` (N, >=3) with the guess `initial` (4, 4) or None."""
    radius = reach(source, max_range) + margin
    xy = target[:, :2]
    if initial is not None:
        centre = np.asarray(initial, dtype=np.float64)[:3, 3]
        keep = np.einsum('ij,ij->i', xy - centre[:2], xy - centre[:2]) <= radius * radius
        if keep.all():
            return TargetFrame('scan', target, np.eye(4), 0.0, len(target))
        return TargetFrame('crop', _moved(target[keep], -centre), _shift(-centre), radius, len(target))
    # a scan-sized target: the Registrar's range crop around its origin keeps nearly all of it
    far = np.einsum('ij,ij->i', xy, xy) > max(max_range, radius) ** 2
    if far.mean() <= TILE_SHARE:
        return TargetFrame('scan', target, np.eye(4), 0.0, len(target))
    low, high = xy.min(axis=0), xy.max(axis=0)
    centre = np.append((low + high) / 2, np.median(target[:, 2]))
    tile_radius = float(np.linalg.norm(high - low) / 2)
    return TargetFrame('tile', _moved(target, -centre), _shift(-centre), tile_radius, len(target))


def register_framed(registrar, source, frame: TargetFrame, initial=None, headings=None):
    """Registrar result of `source` to the framed target, back in the target's own frame (transform and
    points_target)."""
    if frame.mode == 'tile':
        t0 = time.perf_counter()
        tile = registrar.configured(max_range=frame.radius + 1.0, max_points=TILE_POINTS).prepare(frame.points)
        result = registrar.register_global(registrar.prepare(source), tile, max(int(headings or 0), 2))
        result.timings_ms['total'] = (time.perf_counter() - t0) * 1e3
    else:
        start = None if initial is None else frame.offset @ initial
        result = registrar.register(source, frame.points, initial=start, headings=headings)
    if frame.mode != 'scan':
        back = np.linalg.inv(frame.offset)
        result.transform = back @ result.transform
        if result.network_transform is not None:
            result.network_transform = back @ result.network_transform
        if result.points_target is not None:
            result.points_target = transform_points(result.points_target, back).astype(np.float32)
    return result


def _shift(offset):
    M = np.eye(4)
    M[:3, 3] = offset
    return M


def _moved(points, offset):
    moved = np.array(points, dtype=np.float32)
    moved[:, :3] += offset.astype(np.float32)
    return moved
