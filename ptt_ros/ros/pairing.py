"""Approximate-time pairing of two message streams (message_filters is not on PyPI)."""
from collections import deque


class PairMatcher:
    """Pairs a source and a target item whose stamps differ by at most `max_time_diff` seconds.

    Each side keeps its last `buffer` unpaired items. When an item arrives, the other side's item with the nearest
    stamp within the tolerance is its partner; the other side's items older than that partner can no longer pair
    (stamps increase on each side) and are discarded, as are items pushed out of a full buffer: both count as
    unmatched.
    """

    SIDES = ('source', 'target')

    def __init__(self, max_time_diff, buffer=10):
        self.max_time_diff = float(max_time_diff)
        self._waiting = {side: deque() for side in self.SIDES}
        self._buffer = buffer

    def add(self, side, stamp, item):
        """Offer `item` stamped `stamp` (s) on `side`; returns ((source, target) or None, unmatched count)."""
        other = self._waiting[self.SIDES[1 - self.SIDES.index(side)]]
        best = None
        for index, (other_stamp, _) in enumerate(other):
            gap = abs(other_stamp - stamp)
            if gap <= self.max_time_diff and (best is None or gap < best[0]):
                best = (gap, index)
        if best is not None:
            unmatched = best[1]
            for _ in range(best[1]):
                other.popleft()
            partner = other.popleft()[1]
            pair = (item, partner) if side == 'source' else (partner, item)
            return pair, unmatched
        mine = self._waiting[side]
        mine.append((stamp, item))
        unmatched = 0
        while len(mine) > self._buffer:
            mine.popleft()
            unmatched += 1
        return None, unmatched

    def clear(self):
        for waiting in self._waiting.values():
            waiting.clear()
