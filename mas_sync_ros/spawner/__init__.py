"""The spawner: start a run's processes, watch them, judge the run (no ROS)."""
