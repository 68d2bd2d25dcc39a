name: paper_manipulators_30
description: >
  Sec. 6.1 of the paper: 30 one-link manipulators, pinning agents 1, 2, 16 and 23, every
  link (leader -> pin arcs included) failing at rate 1/s and repaired at rate 1.5/s, 10 links
  broken at t = 0 so that the initial graph has no spanning tree.  The paper's graph figure
  is missing; this healthy graph is ours (docs/scenarios.md): four clusters of 7-8 agents,
  each a depth-3 tree under its pin with one 2-cycle and one side arc, joined by 9 arcs
  between clusters, 47 arcs in all, every agent at most 4 arcs from the leader.
plant: manipulator
agents: 30
pins: [1, 2, 16, 23]
arcs:
  # cluster of pin 1
  - [1, 3]
  - [1, 4]
  - [3, 5]
  - [3, 6]
  - [4, 7]
  - [4, 8]
  - [8, 4]
  - [6, 5]
  # cluster of pin 2
  - [2, 9]
  - [2, 10]
  - [9, 11]
  - [9, 12]
  - [10, 13]
  - [10, 14]
  - [14, 15]
  - [15, 14]
  - [13, 12]
  # cluster of pin 16
  - [16, 17]
  - [16, 18]
  - [17, 19]
  - [17, 20]
  - [18, 21]
  - [18, 22]
  - [22, 18]
  - [21, 20]
  # cluster of pin 23
  - [23, 24]
  - [23, 25]
  - [24, 26]
  - [24, 27]
  - [25, 28]
  - [25, 29]
  - [29, 30]
  - [30, 29]
  - [28, 27]
  # between clusters
  - [5, 9]
  - [12, 7]
  - [15, 19]
  - [20, 13]
  - [22, 26]
  - [27, 21]
  - [30, 3]
  - [6, 28]
  - [11, 17]
links:
  model: exponential
  failure_rate: 1.0      # lambda [1/s]
  repair_rate: 1.5       # mu [1/s]
  initially_broken: 10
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
