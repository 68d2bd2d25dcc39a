name: counterexample_3
description: >
  Sec. 3.1's counterexample: three agents and three topologies cycled with equal dwell
  times.  In (a) the leader reaches 1 while 2 also feeds 1; in (b) the leader reaches 2 while
  3 feeds 2; in (c) the leader reaches 3 while 1 feeds 3.  No topology has a spanning tree;
  their union has.  The paper gives no plant or dwell time for it: we use the manipulator
  and 1 s.
plant: manipulator
agents: 3
links:
  model: cyclic
  dwell: 1.0
  graphs:
    - [[0, 1], [2, 1]]
    - [[0, 2], [3, 2]]
    - [[0, 3], [1, 3]]
control:
  protocol: ntm
  gain: adaptive
  kappa: 5.0
  gamma0: 1.0
  k_star: 2.0
  gain_cap: auto
simulation:
  mode: sampled
  horizon: 30.0
  control_period: 0.01
  substeps: 1
  record_period: 0.05
initial:
  leader: [0.5, 0.5, 0.0, 0.0]
  spread: 1.0
