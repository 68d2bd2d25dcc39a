"""Times as messages and clocks carry them: seconds <-> ``(sec, nanosec)``, a clock's now."""

from __future__ import annotations

from typing import Any, Tuple

NANOSECONDS_PER_SECOND = 1_000_000_000


def split_time(t: float) -> Tuple[int, int]:
    """Seconds -> ``(sec, nanosec)``, rounded to the nanosecond."""
    return divmod(int(round(t * NANOSECONDS_PER_SECOND)), NANOSECONDS_PER_SECOND)


def join_time(sec: int, nanosec: int) -> float:
    """``(sec, nanosec)`` -> seconds."""
    return sec + nanosec * 1e-9


def clock_seconds(clock: Any) -> float:
    """Return a clock's now in seconds: any clock whose ``now()`` has ``nanoseconds`` (rclpy's)."""
    return clock.now().nanoseconds * 1e-9
