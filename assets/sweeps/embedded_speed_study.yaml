# Speed study on the embedded policy's own task (issue 11 item 3): libero_object task 0, which the
# embedded policy does (86 %) and where manner words change its speed (quickly/slowly ~2.2x), so a
# neuron effect can be measured against the language effect. 10 init states per cell, horizon 400
# (slow runs can finish). Signs: clamp writes sign*alpha, so alpha > 0 pushes each neuron towards
# the concept side of its value vector ("fast"), alpha < 0 away from it.
# Cost: 170 rollouts of <= 400 steps. Run: vlalens sweep assets/sweeps/embedded_speed_study.yaml --out DIR
# Before running: (1) fill attributed_fast from `vlalens attribute --metric speed --json` (top 3, with
# their signs); (2) build the SAE speed vector: vlalens sae vector --axis fast_slow --name fast_slow.
# The concept steps read the value-vector projection, cached on disk after the first
# `vlalens neurons --concept fast` (build it once before the sweep, or every worker builds it).
name: embedded_speed_study
model: embedded
horizon: 400
seeds: [0]
tasks:
  - {suite: libero_object, task: 0, inits: 10}
alphas: [-10, -5, 5, 10]
record_poses: false
conditions:
  - {name: baseline}
  # The language effect: the trained manner-word form is "quickly pick up the alphabet soup ...".
  - {name: prompt_quickly, spec: 'prompt:"quickly "'}
  - {name: prompt_slowly, spec: 'prompt:"slowly "'}
  # Keyword cluster: the top-3 signed 'fast' neurons of the steerable layers (what their value
  # vectors say); each row's `resolved` column names them, e.g. clamp:L25:1187-,L27:188-,...@10.
  - {name: keyword_fast, spec: "concept:fast/3@10", control: random_fast}
  # PLACEHOLDER neurons (layer 0, chosen only to be obviously fake): replace with the top-3 of
  # `vlalens attribute --metric speed` (what the neurons do), keeping each one's sign, e.g.
  # "clamp:L22:613-,L26:95,L25:1187-@10", and give it a random control with its own layer/sign pattern.
  - {name: attributed_fast, spec: "clamp:L0:0-,L0:1-,L0:2-@10", control: random_fast}
  # SAE latent steering along the fast-slow steering vector (seed A eq. 1 on "quickly/slowly" pairs).
  - {name: sae_fast_slow, spec: "sae:L16:v=fast_slow@8", alphas: [-8, 8]}
  # Matched random control: one random neuron in each layer of the keyword cluster, with its sign;
  # 10 draws paired with the 10 inits (init i runs draw i): 10 rollouts per alpha, 10 clusters.
  - {name: random_fast, spec: "random:~fast/3@10#0", draws: 10, pair_draws: true}
