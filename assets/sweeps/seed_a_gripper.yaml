# Seed A's Fig. 3 on the embedded policy: gripper open/closed step ratio vs alpha for the SAE
# open-vs-close steering vector (assets/sae/vectors/open_close.safetensors, layer 16), beside the
# "open" value-vector neurons clamped and matched random neurons. (L29 is the last VLM layer and
# cannot reach the actions, so the open neuron L29:826 is left out.)
name: seed_a_gripper
model: embedded
horizon: 200
seeds: [0]
tasks:
  - {suite: libero_object, task: 0, inits: 10}
alphas: [-8, -4, 0, 4, 8, 16]
conditions:
  - {name: baseline}
  - {name: sae_open_close, spec: "sae:L16:v=open_close@1"}
  - {name: open_neurons, spec: "clamp:L27:230,L21:282@5", alphas: [5, 10], control: random_open}
  - {name: random_open, spec: "random:L27,L21@5#0", alphas: [5, 10], draws: 20}
