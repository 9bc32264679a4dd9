# Seed B's cluster sweep (Tables 2-3; seed B: the value-vector neuron-steering study the README cites):
# baseline, prompt, the fast cluster and a layer- and sign-matched random cluster (20 independent
# draws) at alpha 2, 5, 10; 10 rollouts from distinct init states on two libero_10 tasks.
# MEANT FOR A REAL CHECKPOINT (e.g. model: HuggingFaceVLA/smolvla_libero): the embedded policy was
# never trained on libero_10 and never succeeds there, so a speed effect on it says nothing (for the
# embedded policy use embedded_speed_study.yaml). The neuron ids are those of the embedded model's
# SmolLM2-135M, signed: L25:1187(-), L27:188(-), L24:108(-) carry "fast" on the negative side of their
# value vectors, so clamp writes -alpha there; L29:796(+) is the last layer (no effect on actions,
# kept as in seed B). On another checkpoint the ids name other neurons: use the per-model forms
# "concept:fast/4/L21-28@5" and "random:~fast/4/L21-28@5#0" instead.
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
  - {name: fast_cluster, spec: "clamp:L25:1187-,L27:188-,L24:108-,L29:796@5", control: random_cluster}
  - {name: random_cluster, spec: "random:L25-,L27-,L24-,L29@5#0", draws: 20}
