"""Exceptions of the core."""


class ScenarioError(ValueError):
    """
    A scenario (file, override or plant definition) is invalid.

    The message starts with the offending key, e.g. ``links.failure_rate: must be > 0``.
    """
