name: observer_counterexample_3
description: >
  A small distributed observer (Sec. 5.2) on Sec. 3.1's counterexample: three local
  observers, three topologies cycled with 1 s dwell times, none with a spanning tree.  The
  one-link manipulator is the external system; the agent the leader reaches in the current
  topology measures y0 = (q1, q2), the two angles (velocities are not measured).  Each agent
  is reachable a third of the time, above this observer's break-even fraction.
plant: manipulator
observer:
  C: [[1.0, 0.0, 0.0, 0.0],    # q1, link angle
      [0.0, 1.0, 0.0, 0.0]]    # q2, motor angle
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
  kappa: 2.5             # inside the ZOH cap (8.4 at 10 ms)
  gamma0: 2.0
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
