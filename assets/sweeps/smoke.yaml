# A minutes-long smoke sweep: 2 inits x (baseline, a failing steer, 2 random draws), 16 steps.
name: smoke
model: embedded
horizon: 16
seeds: [0]
tasks:
  - {suite: libero_object, task: 0, inits: 2}
alphas: [5]
record_poses: true
conditions:
  - {name: baseline}
  - {name: out_of_range, spec: "clamp:L25:99999@5"}
  - {name: random, spec: "random:L25@5#0", draws: 2}
