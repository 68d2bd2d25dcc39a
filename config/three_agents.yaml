# One configuration for every node of a 3-agent run by hand (README: "Run it by hand"):
#   ros2 run mas_sync_ros <node> --ros-args --params-file <this file> [-p agent_id:=N]
# Every node reads the keys it declares and ignores the others; every node of a run must
# load the same configuration (the clock refuses a node that differs, naming the keys).
# No run_id here: the run id check is off (the summary says run_id_check: false); give every
# node the same `-p run_id:=r<hex>` (a letter first) to turn it on (README: "Who may write on a run's topics").
# A run never overwrites another: run_dir must not hold one (each node refuses its own
# files of an earlier run); give every node the same new `-p run_dir:=DIR` for the next run.
/**:
  ros__parameters:
    scenario: counterexample_3   # a packaged scenario (mas-sync scenarios) or a YAML path
    seed: 1                      # link schedule and initial states
    mode: lockstep               # lockstep (reproduces mas-sync simulate) or realtime
    horizon: 10.0                # [s] of sim time; 0 keeps the scenario's
    run_dir: runs/by_hand        # trace.csv, summary.json, bag/, links.json, agents/
