# A lighter seed A Fig. 3 (seed A: the SAE latent-steering study the README cites) on the embedded
# policy: gripper open/closed step ratio vs alpha for the SAE open-vs-close steering vector
# (assets/sae/vectors/open_close.safetensors, layer 16), the "open" value-vector neurons
# (L27:230(+), L21:282(+)) and matched random neurons, and for the vector matched random vectors
# (random-vector: v's values on as many other features, same decoded edit length): 10 draws paired
# with the 10 inits, so each alpha costs 10 rollouts yet covers 10 different random draws.
# 130 rollouts of <= 160 steps.
name: seed_a_gripper_lite
model: embedded
horizon: 160
seeds: [0]
tasks:
  - {suite: libero_object, task: 0, inits: 10}
alphas: [-8, 8, 16]
record_poses: false
conditions:
  - {name: baseline}
  - {name: sae_open_close, spec: "sae:L16:v=open_close@1", control: random_vector}
  - {name: open_neurons, spec: "clamp:L27:230,L21:282@5", control: random_open}
  - {name: random_open, spec: "random:L27,L21@5#0", draws: 10, pair_draws: true}
  - {name: random_vector, spec: "random-vector:L16:~open_close@1#0", draws: 10, pair_draws: true}
