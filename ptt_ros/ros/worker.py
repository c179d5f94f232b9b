"""The hand-off between ROS callbacks and the inference thread: a bounded queue where the newest item wins, except
for the items held while the consumer is on a slow step."""
import threading
from collections import deque


class DropOldestQueue:
    """Bounded FIFO; `put` never blocks: when full, the oldest waiting item is dropped (and reported).

    size: how many items wait normally. hold_size: how many wait while `put(..., hold=True)` says the consumer is
    on a slow step (a recovery), and after it until every item held has been taken: the backlog drains in order,
    none dropped unless hold_size are waiting."""

    def __init__(self, size=1, hold_size=None):
        if size < 1 or (hold_size is not None and hold_size < 1):
            raise ValueError('size and hold_size must be >= 1')
        self._items = deque()         # (item, held)
        self._size = size
        self._hold_size = max(size, hold_size or size)
        self._cond = threading.Condition()
        self._closed = False

    def put(self, item, hold=False):
        """Queue `item` (held with `hold`); returns how many waiting items were dropped to make room."""
        with self._cond:
            hold = hold or any(held for _, held in self._items)
            dropped = 0
            while len(self._items) >= (self._hold_size if hold else self._size):
                self._items.popleft()
                dropped += 1
            self._items.append((item, hold))
            self._cond.notify()
            return dropped

    def get(self, timeout=None):
        """The oldest waiting item, or None when `timeout` (s) passed or the queue was closed."""
        with self._cond:
            if not self._items and not self._closed:
                self._cond.wait(timeout)
            return self._items.popleft()[0] if self._items else None

    def clear(self):
        """Drop every waiting item; returns how many."""
        with self._cond:
            count = len(self._items)
            self._items.clear()
            return count

    def close(self):
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    @property
    def closed(self):
        return self._closed

    def __len__(self):
        return len(self._items)
