# Seed A's Fig. 3: gripper open/closed step ratio vs alpha for an open/close direction, against
# matched random neurons. Swap in an SAE steer (sae:L16:v=open_close@4) once an SAE is trained.
name: seed_a_gripper
model: embedded
horizon: 300
seeds: [0]
tasks:
  - {suite: libero_object, task: 0, inits: 5}
alphas: [0, 2, 5, 10, 20]
conditions:
  - {name: baseline}
  - {name: open_L29_826, spec: "clamp:L29:826@5", control: random_1}
  - {name: random_1, spec: "random:L29@5#0", draws: 20}
