"""Asynchronous inference in one process, as LeRobot's robot client does it for SmolVLA: the next chunk is
computed from the latest observation while the current one executes.

The rollout loop asks for a new chunk when no chunk is being computed and at most `threshold` × chunk size
actions are left in the queue (LeRobot's `chunk_size_threshold`); the chunk is computed in a background
thread from that step's observation and merged into the queue when it is ready. A chunk computed from the
observation at step k holds the actions of steps k, k+1, …: those whose step has passed are dropped, those
the queue still holds are blended (LeRobot's `weighted_average`: 0.3 old + 0.7 new), the rest appended.
When the queue runs dry before the chunk is ready, the loop waits for it (a stall, counted).

The result depends on how long a chunk takes on this machine, so async rollouts are not reproducible bit
for bit and are labelled `execution: async` in every result; studies keep the synchronous loop.
"""

from __future__ import annotations

import threading
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np

THRESHOLD = 0.5
OLD_WEIGHT = 0.3


class AsyncChunks:
    def __init__(self, model, chunk_size: int, threshold: float = THRESHOLD, lock=None):
        """`lock`: held while a chunk is computed (the rollout's LiveSteers.busy: a side job or an analysis
        pass of the dashboard waits for the background chunk instead of racing it)."""
        if not 0 <= threshold < 1:
            raise ValueError(f"async threshold {threshold!r} is invalid: expected a fraction in [0, 1)")
        self.model, self.chunk_size, self.threshold = model, chunk_size, threshold
        self.lock = lock if lock is not None else threading.RLock()
        self.queue: dict[int, np.ndarray] = {}  # step -> action
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="vlalens-chunk")
        self._pending: tuple[Future, int] | None = None
        self.stalls = 0
        self.chunks = 0

    @property
    def label(self) -> str:
        return f"async (threshold {self.threshold:g}, weighted average {OLD_WEIGHT:g}/{1 - OLD_WEIGHT:g})"

    def wants_observation(self, step: int) -> bool:
        """True when the loop should render and hand over this step's observation for a new chunk."""
        if self._pending is not None:
            return False
        left = sum(1 for s in self.queue if s >= step)
        return left <= self.threshold * self.chunk_size

    def submit(self, obs: dict, step: int, noise=None) -> None:
        """Compute the chunk of `obs` at `step` in the background (`noise`: its start noise, None to draw one)."""
        self._pending = (self._pool.submit(self._compute, obs, step, noise), step)
        self.chunks += 1

    def _compute(self, obs, step, noise):
        with self.lock:
            return self.model.predict_chunk(obs, step, noise=noise)

    def action(self, step: int) -> np.ndarray:
        """The action for `step`: merges a finished chunk first; waits for the pending one if the queue is dry."""
        if self._pending is not None and (self._pending[0].done() or step not in self.queue):
            if not self._pending[0].done() and self.chunks > 1:
                self.stalls += 1  # the queue ran dry (the first chunk's wait is no stall)
            self._merge(step)
        return self.queue.pop(step)

    def _merge(self, step: int) -> None:
        future, start = self._pending
        self._pending = None
        chunk = future.result()  # re-raises what the computation raised (RolloutStopped included)
        for i, a in enumerate(chunk):
            s = start + i
            if s < step:
                continue  # executed while the chunk was being computed
            self.queue[s] = OLD_WEIGHT * self.queue[s] + (1 - OLD_WEIGHT) * a if s in self.queue else a

    def wait(self) -> None:
        """Blocks until the chunk being computed is ready (merged at the next `action`): the model is then
        free for another pass (a what-if) without racing the background one."""
        if self._pending is not None:
            self._pending[0].exception()

    def close(self) -> None:
        """Waits for a chunk still being computed (its hooks must be gone before the caller's are removed)."""
        if self._pending is not None:
            try:
                self._pending[0].result()
            except Exception:
                pass
            self._pending = None
        self._pool.shutdown(wait=True)
