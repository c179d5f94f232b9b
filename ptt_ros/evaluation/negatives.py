"""`ptt eval --negatives N`: pairs of scans that share nothing, which every method should reject.

A negative pair is two evaluated scans whose ground-truth positions lie more than NEGATIVE_APART_M apart (straight
line, so that a loop back to a place is not counted). Each method registers the pair as a two-scan sequence (the
earlier scan as target, no guess) and is scored by whether it flags the result.
"""
import numpy as np
from tqdm import tqdm

from ptt_ros.errors import UserError

NEGATIVE_APART_M = 100.0


def choose_negatives(gt_poses: np.ndarray, count: int, seed: int = 0, apart: float = NEGATIVE_APART_M) -> list:
    """`count` (target, source) positions into gt_poses (F, 4, 4) lying more than `apart` m apart, drawn at random:
    a random scan that has such partners, then one of them."""
    xyz = np.asarray(gt_poses)[:, :3, 3]
    far = lambda a: np.nonzero(np.linalg.norm(xyz - xyz[a], axis=1) > apart)[0]  # noqa: E731
    candidates = [a for a in range(len(xyz)) if len(far(a))]
    if not candidates:
        span = float(np.linalg.norm(xyz - xyz[0], axis=1).max()) if len(xyz) else 0.0
        raise UserError(f'--negatives: no two evaluated scans lie more than {apart:g} m apart (they span '
                        f'{span:.1f} m from the first); negatives need a longer recording')
    rng = np.random.default_rng(seed)
    pairs = []
    for _ in range(count):
        a = int(rng.choice(candidates))
        b = int(rng.choice(far(a)))
        pairs.append((min(a, b), max(a, b)))
    return pairs


def run_negatives(source, evaluation, methods, count, seed=0, progress=True) -> dict:
    """{method name: (pairs, rejected)} over `count` negative pairs of the evaluated frames of `source`."""
    chosen = choose_negatives(evaluation.gt_poses, count, seed)
    wanted = {int(evaluation.indices[k]) for pair in chosen for k in pair}
    scans = {}
    for frame in source.frames():          # a second pass, keeping only the scans the pairs need
        if frame.index in wanted:
            scans[frame.index] = frame.load()
    rejected = {m.name: 0 for m in methods}
    for t, s in tqdm(chosen, desc='negatives', unit='pair', disable=not progress):
        target, src = scans[int(evaluation.indices[t])], scans[int(evaluation.indices[s])]
        for method in methods:
            method.reset()
            method.step(target)
            rejected[method.name] += bool(method.step(src).flagged)
    for method in methods:
        method.reset()
    return {name: (len(chosen), n) for name, n in rejected.items()}
