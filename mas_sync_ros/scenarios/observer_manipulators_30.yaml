name: observer_manipulators_30
description: >
  Sec. 5.2's distributed observer (Corollary 2) on the paper's manipulator network: the
  one-link manipulator is the external system, only the pinning agents 1, 2, 16, 23 measure
  its output y0 = C x0 (the link angle q1), every link fails and is repaired as in
  paper_manipulators_30.  Each agent estimates the full state of x0.  The paper does not
  simulate this case; the graph and fault model are those of paper_manipulators_30.
plant: manipulator
observer:
  C: [[1.0, 0.0, 0.0, 0.0]]     # measures the link angle q1 only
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
  kappa: 0.1            # the ZOH cap at 10 ms is 0.14-0.55 for this observer loop
  gamma0: 0.05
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
