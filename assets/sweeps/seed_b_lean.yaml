# Seed B's lean sweep (Table 1): single neurons at alpha 10 and prompt variants, task 0.
# MEANT FOR A REAL CHECKPOINT (e.g. model: HuggingFaceVLA/smolvla_libero): the embedded policy never
# succeeds on libero_10 (use embedded_speed_study.yaml for it). Neuron ids are the embedded model's
# SmolLM2-135M ones with their concept signs: fast L25:1187(-), slow L19:1207(+), up L28:1490(+);
# clamp writes sign*alpha. On another checkpoint the ids name other neurons. Each neuron has its own
# matched random control (a random neuron of its layer, its sign; 10 draws paired with the 10 inits).
name: seed_b_lean
model: embedded
horizon: 600
seeds: [42]
tasks:
  - {suite: libero_10, task: 0, inits: 10}
alphas: [10]
conditions:
  - {name: baseline}
  - {name: prompt_fast, spec: 'prompt:"move fast, "'}
  - {name: prompt_slow, spec: 'prompt:"move slowly, "'}
  - {name: prompt_high, spec: 'prompt:"move high, "'}
  - {name: prompt_low, spec: 'prompt:"move low, "'}
  - {name: fast_L25_1187, spec: "clamp:L25:1187-@10", control: random_L25}
  - {name: slow_L19_1207, spec: "clamp:L19:1207@10", control: random_L19}
  - {name: up_L28_1490, spec: "clamp:L28:1490@10", control: random_L28}
  - {name: random_L25, spec: "random:L25-@10#0", draws: 10, pair_draws: true}
  - {name: random_L19, spec: "random:L19@10#0", draws: 10, pair_draws: true}
  - {name: random_L28, spec: "random:L28@10#0", draws: 10, pair_draws: true}
