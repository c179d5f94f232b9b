"""The hand-off between ROS callbacks and the inference thread: a bounded queue where the newest item wins."""
import threading
from collections import deque


class DropOldestQueue:
    """Bounded FIFO; `put` never blocks: when full, the oldest waiting item is dropped (and reported)."""

    def __init__(self, size=1):
        if size < 1:
            raise ValueError('size must be >= 1')
        self._items = deque()
        self._size = size
        self._cond = threading.Condition()
        self._closed = False

    def put(self, item):
        """Queue `item`; returns how many waiting items were dropped to make room (0 or 1)."""
        with self._cond:
            dropped = 0
            while len(self._items) >= self._size:
                self._items.popleft()
                dropped += 1
            self._items.append(item)
            self._cond.notify()
            return dropped

    def get(self, timeout=None):
        """The oldest waiting item, or None when `timeout` (s) passed or the queue was closed."""
        with self._cond:
            if not self._items and not self._closed:
                self._cond.wait(timeout)
            return self._items.popleft() if self._items else None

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
