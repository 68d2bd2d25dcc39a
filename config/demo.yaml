# One configuration for every node of the 30-agent demo run by hand (README: "Run it by
# hand"): the paper's 30 manipulators, lockstep, 30 s.
#   ros2 run mas_sync_ros <node> --ros-args --params-file <this file> [-p agent_id:=N]
# Every node reads the keys it declares and ignores the others; every node of a run must
# load the same configuration (the clock refuses a node that differs, naming the keys).
# A run never overwrites another: run_dir must not hold one (each node refuses its own
# files of an earlier run); give every node the same new `-p run_dir:=DIR` for the next run.
/**:
  ros__parameters:
    scenario: paper_manipulators_30
    seed: 1
    mode: lockstep
    horizon: 30.0                # [s] of sim time
    run_dir: runs/demo_by_hand
