"""User ``f`` functions (``module:function``) for the tests of the load-time check."""

import numpy as np


def scalar(x):
    """Return one number for all states."""
    return 0.0


def nothing(x):
    """Return None."""
    return None


def writes(x):
    """Return zeros after writing into the state."""
    x[:, 0] = 7.0
    return np.zeros_like(x)


def not_finite(x):
    """Return a state's worth of inf."""
    return np.full(x.shape, np.inf)


def fails(x):
    """Raise."""
    raise RuntimeError('the user code failed\nover two lines')


def strings(x):
    """Return text."""
    return np.full(x.shape, 'a')


def zeros(x):
    """Return a new array of zeros: a good f."""
    return np.zeros(x.shape)
