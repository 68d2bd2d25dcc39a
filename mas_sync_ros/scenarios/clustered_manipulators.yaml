name: clustered_manipulators
description: >
  The paper's manipulator network for any N (select it with --set agents=N): clusters of 8
  agents, each a binary tree under its pinned first agent with one 2-cycle and one side arc,
  the clusters joined in a ring (core.graph.clustered_arcs).  Same plant, fault model and
  control as paper_manipulators_30; 10 links broken at t = 0.
plant: manipulator
agents: 30
generate:
  kind: clustered
  cluster_size: 8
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
