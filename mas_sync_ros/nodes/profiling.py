"""Callback profiling (``profile_callbacks``): thread CPU per callback, one hook."""

from __future__ import annotations

import time
from typing import Callable, Dict, List, Optional, Sequence


class CallbackProfile:
    """
    CPU time of a node's callbacks and of chosen calls inside them (``profile_callbacks``).

    Each wrapped callable adds its calls and the thread CPU time they took
    (``time.thread_time``) under its name; :meth:`report` gives those and the process CPU
    time since the first call of ``start_on`` (the run window, start-up left out).  The
    numbers ``scripts/bench/profile_followers.py`` prints; off (nothing wrapped) by default.
    """

    def __init__(self, start_on: str) -> None:
        self.calls: Dict[str, List[float]] = {}
        self._start_on = start_on
        self._process_start: Optional[float] = None

    def wrap(self, name: str, fn: Callable) -> Callable:
        """Return ``fn`` timed under ``name``."""
        entry = self.calls.setdefault(name, [0, 0.0])

        def timed(*args, **kwargs):
            if self._process_start is None and name == self._start_on:
                self._process_start = time.process_time()
            t0 = time.thread_time()
            try:
                return fn(*args, **kwargs)
            finally:
                entry[0] += 1
                entry[1] += time.thread_time() - t0
        return timed

    def report(self) -> Dict[str, object]:
        """Return calls and CPU seconds per name, and process CPU seconds since the start."""
        window = (None if self._process_start is None
                  else time.process_time() - self._process_start)
        return {'process_cpu_s': window,
                'calls': {n: {'count': int(c), 'cpu_s': t} for n, (c, t) in self.calls.items()}}

    def wrap_methods(self, owner: object, names: Sequence[str], prefix: str = '') -> None:
        """Time ``owner``'s methods ``names`` (instance attributes shadow the methods)."""
        for name in names:
            setattr(owner, name, self.wrap(prefix + name, getattr(owner, name)))


#: The stepper node's callbacks and calls a profile times (``profile_callbacks``).
NODE_CALLS = ('on_clock', 'on_links', 'on_neighbour', 'on_leader', 'on_deadline', '_send',
              '_handle')
#: The core stepper's calls a profile times, named ``stepper.<call>``.
STEPPER_CALLS = ('on_clock', 'on_links', 'on_sample', 'on_leader', 'on_deadline')


def profile_stepper_node(node: object, stepper: object) -> CallbackProfile:
    """
    Time a stepper node's callbacks and its stepper's calls: the one profiling hook.

    Call it before the node's endpoints and timers take its callbacks, so that they take
    the timed ones.  The run window starts at the first tick (``on_clock``).
    """
    profile = CallbackProfile(start_on='on_clock')
    profile.wrap_methods(node, NODE_CALLS)
    profile.wrap_methods(stepper, STEPPER_CALLS, prefix='stepper.')
    return profile
