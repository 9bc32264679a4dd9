# Seed B's cluster sweep (Tables 2-3): baseline, prompt, 5-neuron fast cluster and a layer-matched
# random cluster (20 independent draws) at alpha 2, 5, 10; 10 rollouts from distinct init states.
# Neuron ids: SmolLM2-135M value vectors (FACTS.md), not the paper's SmolVLA-500M ones.
name: seed_b_cluster
model: embedded
device: cpu
horizon: 600
seeds: [42]
tasks:
  - {suite: libero_10, task: 0, inits: 10}
  - {suite: libero_10, task: 1, inits: 10}
alphas: [2, 5, 10]
record_poses: false
conditions:
  - {name: baseline}
  - {name: prompt_fast, spec: 'prompt:"move fast, "'}
  - {name: fast_cluster, spec: "clamp:L25:1187,L27:188,L24:108,L29:796@5", control: random_cluster}
  - {name: random_cluster, spec: "random:L25,L27,L24,L29@5#0", draws: 20}
