"""difference.png draws the difference it measures: its floor is below it, and marked."""

from mas_sync_ros.tool.report import difference_floor
import numpy as np
import pytest

pytestmark = pytest.mark.unit


def test_the_floor_is_a_decade_below_the_smallest_positive_difference():
    # The demo's 1.41e-14 was drawn flat at the old fixed floor of 1e-12.
    assert difference_floor(np.array([0.0, 1.41e-14, 3e-13, np.nan])) == pytest.approx(1e-15)
    assert difference_floor(np.array([2.0, 0.5])) == pytest.approx(0.01)
    assert difference_floor(np.array([0.0, 0.0])) == 1e-300  # equal runs: all at the floor
