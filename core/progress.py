"""Progress of first-use work (the vocabulary projection, density's word embeddings, an SAE load) for
whoever asked for it: the CLI shows tqdm bars, the dashboard a line under the widget that started it.

Listeners are per thread: the dashboard applies a spec in one of viser's pool threads and the work it
starts runs in that thread, so a listener there never hears another tab's or the worker's work.

    with listen(lambda what, done, total: print(what, done, total)):
        project_all(weights)            # reports ("vocabulary projection", i, 30) per layer
"""

from __future__ import annotations

import threading
from contextlib import contextmanager
from typing import Callable

Listener = Callable[[str, int, int], None]
_local = threading.local()


@contextmanager
def listen(fn: Listener):
    """`fn(what, done, total)` hears every report made in this thread inside the block."""
    stack = _local.__dict__.setdefault("stack", [])
    stack.append(fn)
    try:
        yield
    finally:
        stack.remove(fn)


def report(what: str, done: int, total: int) -> None:
    """Tell this thread's listeners, innermost first, that `done` of `total` parts of `what` are finished
    (a listener that raises is not the work's problem: it is skipped)."""
    for fn in reversed(list(getattr(_local, "stack", ()))):
        try:
            fn(what, int(done), int(total))
        except Exception:
            pass
