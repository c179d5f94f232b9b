"""The 'bev' hypothesis: both scans' above-ground structure as bird's-eye occupancy grids, cross-correlated by FFT at
every yaw in YAW_STEP_DEG steps; the best peaks, tightened by point-to-point ICP on the structure, compete with the
other hypotheses by the structure they align.

It needs no features: on pairs 20-50 m apart, where the backbone's and the encoder's matches hold 2-3 % inliers,
the structure itself still lines up (a ground vehicle: yaw and a horizontal shift; roll, pitch and height are left
to ICP and GICP). Along a straight road the correlation has no peak along it; the local solves cover that case.
"""
import numpy as np

from ptt_ros.geometry import planar_offset, transform_points, umeyama_alignment

CELLS = 128                   # grid side in cells: the grid spans CELLS x cell metres around each scan's origin
YAW_STEP_DEG = 3.0            # at 40 m a 3 deg step is 2 m of arc: within a cell or two, where ICP pulls it in
OCCUPANCY_CAP = 3.0           # points a cell counts at most: a wall's many points do not drown the rest
PEAKS_APART_DEG = 10.0        # the candidates' yaws lie this far apart at least
ICP_DISTANCES = (3.0, 1.5, 1.0, 1.0)   # m at scale 1: the max correspondence distance of each ICP iteration


def occupancy(xy: np.ndarray, cell: float) -> np.ndarray:
    """Points (N, 2) -> (CELLS, CELLS) float32 counts of the cells around the origin, capped at OCCUPANCY_CAP."""
    ij = np.floor(xy / cell).astype(np.int64) + CELLS // 2
    inside = ((ij >= 0) & (ij < CELLS)).all(axis=1)
    counts = np.bincount(ij[inside, 0] * CELLS + ij[inside, 1], minlength=CELLS * CELLS)
    return np.minimum(counts, OCCUPANCY_CAP).astype(np.float32).reshape(CELLS, CELLS)


def correlation_peaks(source: np.ndarray, target: np.ndarray, cell: float, span_deg: float = 360.0,
                      count: int = 2) -> list:
    """The `count` best poses (4, 4) T_target_source by occupancy correlation of structure points source (N, 3) and
    target (M, 3), over yaws within +-span_deg / 2 of 0 (360: every yaw), best first, PEAKS_APART_DEG apart."""
    size = 2 * CELLS   # zero padding: a shift wraps around no more
    spectrum = np.fft.rfft2(occupancy(target[:, :2], cell), s=(size, size))
    yaws = np.arange(-span_deg / 2, span_deg / 2, YAW_STEP_DEG) if span_deg < 360 else \
        np.arange(0.0, 360.0, YAW_STEP_DEG)
    found = []
    for chunk in np.array_split(yaws, max(1, len(yaws) // 16)):   # FFTs in batches: fewer calls, bounded memory
        grids = np.stack([occupancy(source[:, :2] @ planar_offset(0.0, 0.0, yaw)[:2, :2].T, cell) for yaw in chunk])
        corr = np.fft.irfft2(np.conj(np.fft.rfft2(grids, s=(size, size))) * spectrum, s=(size, size))
        flat = corr.reshape(len(chunk), -1)
        best = flat.argmax(axis=1)
        for yaw, k, value in zip(chunk, best, flat[np.arange(len(chunk)), best]):
            di, dj = np.unravel_index(k, (size, size))
            di, dj = (d - size if d >= size // 2 else d for d in (di, dj))
            found.append((float(value), float(yaw), di * cell, dj * cell))
    found.sort(key=lambda f: -f[0])
    peaks = []
    for value, yaw, x, y in found:
        if all(abs((yaw - other + 180.0) % 360.0 - 180.0) >= PEAKS_APART_DEG for _, other, _, _ in peaks):
            peaks.append((value, yaw, x, y))
        if len(peaks) == count:
            break
    return [planar_offset(x, y, yaw) for value, yaw, x, y in peaks if value > 0]


def tighten(source: np.ndarray, target_tree, target: np.ndarray, T: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Point-to-point ICP of structure points source (N, 3) onto target (M, 3) (target_tree: their KDTree) from T
    (4, 4), one iteration a distance of ICP_DISTANCES (times `scale`). Returns the (4, 4) pose."""
    T = np.asarray(T, dtype=np.float64)
    for reach in ICP_DISTANCES:
        moved = transform_points(source, T).astype(np.float32)
        dist, idx = target_tree.query(moved, k=1, distance_upper_bound=reach * scale)
        close = np.isfinite(dist)
        if close.sum() < 3:
            break
        T = umeyama_alignment(source[close], target[idx[close]])
    return T


def tightened(source, target, T: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """tighten() of PreparedScan source's structure onto target's from T (4, 4); T itself without structure."""
    src = source.structure_points()
    tgt, tree = target.structure()
    return T if tree is None or len(src) < 3 else tighten(src, tree, tgt, T, scale)


def bev_hypotheses(source, target, score, cell: float, span_deg: float = 360.0, count: int = 2,
                   scale: float = 1.0) -> list:
    """[(T (4, 4), structure alignment)] of the best correlation peaks between PreparedScans source and target,
    each tightened by ICP on their structure; score(source, target, T) -> structure alignment."""
    src = source.structure_points()
    tgt, tree = target.structure()
    if tree is None or len(src) < 3:
        return []
    return [(T, score(source, target, T)) for T in (tightened(source, target, T, scale)
                                                    for T in correlation_peaks(src, tgt, cell, span_deg, count))]
