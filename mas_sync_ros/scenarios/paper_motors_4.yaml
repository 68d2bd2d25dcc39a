name: paper_motors_4
description: >
  Sec. 6.2 of the paper: four Fieldbus motors, six communication networks cycled every 1 s
  (jointly connected, none with a spanning tree).  The paper's network figure is missing;
  these six are ours (docs/scenarios.md).  In four of them an agent reachable from the
  leader also hears an unreachable one, the contamination the mapping removes.  The damping
  sign is the equation's (-D/M, see docs/claims.md); with the leader starting at
  delta = 0, E_q = 1.5 its rotor holds for about 11 s and then slips (unbounded angle).
plant:
  name: motor
  params:
    damping: equation
agents: 4
links:
  model: cyclic
  dwell: 1.0
  graphs:
    - [[0, 1], [1, 2]]
    - [[2, 3], [3, 4], [4, 1]]
    - [[0, 3], [3, 4], [2, 1]]
    - [[0, 1], [4, 1], [1, 3]]
    - [[0, 4], [4, 2], [3, 2]]
    - [[0, 2], [2, 4], [1, 4]]
control:
  protocol: ntm
  gain: adaptive
  kappa: 0.02           # the ZOH cap at 10 ms is 0.028-0.040 for this plant (mas-sync design)
  gamma0: 0.005
  k_star: 2.0
  gain_cap: auto
simulation:
  mode: sampled
  horizon: 30.0
  control_period: 0.01
  substeps: 1
  record_period: 0.05
initial:
  leader: [0.0, 0.0, 1.5]
  spread: 0.5
