# Speed study on the embedded policy's own task (issue 11 item 3): libero_object task 0, which the
# embedded policy does (86 %) and where manner words change its speed (quickly/slowly ~2.2x), so a
# neuron effect can be measured against the language effect. 10 init states per cell, horizon 400
# (slow runs can finish). Signs: clamp writes sign*alpha, so alpha > 0 pushes each neuron towards
# the concept side of its value vector ("fast"), alpha < 0 away from it.
# Cost: 180 rollouts of <= 400 steps. Run: vlalens sweep assets/sweeps/embedded_speed_study.yaml --out DIR
# The concept steps read the value-vector projection, cached on disk after the first
# `vlalens neurons --concept fast` (build it once before the sweep, or every worker builds it).
name: embedded_speed_study
model: embedded
horizon: 400
seeds: [0]
tasks:
  - {suite: libero_object, task: 0, inits: 10}
alphas: [-10, 5, 10]
record_poses: false
conditions:
  - {name: baseline}
  # The language effect: the trained manner-word form is "quickly pick up the alphabet soup ...".
  - {name: prompt_quickly, spec: 'prompt:"quickly "'}
  - {name: prompt_slowly, spec: 'prompt:"slowly "'}
  # Keyword cluster: the top-3 signed 'fast' neurons of the steerable layers (what their value
  # vectors say); each row's `resolved` column names them, e.g. clamp:L25:1187-,L27:188-,...@10.
  - {name: keyword_fast, spec: "concept:fast/3@10", control: random_fast}
  # Attributed cluster: the top-3 neurons of `vlalens attribute --metric speed --frames 64` (what the
  # neurons do to the predicted chunk's speed under "quickly" vs "slowly"; 64 frames from the policy's
  # own rollouts, noise seed 0), each with the sign that raises speed. Its own matched random control
  # (same layers and signs) at the outer alphas.
  - {name: attributed_fast, spec: "clamp:L1:801,L0:1366-,L2:1053-@10", control: random_attributed}
  # SAE latent steering along the fast-slow steering vector (seed A eq. 1 on 48 "quickly/slowly" pairs
  # on recorded frames; assets/sae/vectors/fast_slow.safetensors, rebuild command in assets/sae/README.md).
  - {name: sae_fast_slow, spec: "sae:L16:v=fast_slow@8", alphas: [-8, 8], control: random_vector}
  # Matched random control: one random neuron in each layer of the keyword cluster, with its sign;
  # 10 draws paired with the 10 inits (init i runs draw i): 10 rollouts per alpha, 10 clusters.
  - {name: random_fast, spec: "random:~fast/3@10#0", draws: 10, pair_draws: true}
  - {name: random_attributed, spec: "random:L1,L0-,L2-@10#0", alphas: [-10, 10], draws: 10, pair_draws: true}
  # The vector's matched random control: fast_slow's values on as many other features, same decoded
  # edit length (random-vector:), 10 draws paired with the 10 inits.
  - {name: random_vector, spec: "random-vector:L16:~fast_slow@8#0", alphas: [-8, 8], draws: 10, pair_draws: true}
