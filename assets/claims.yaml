# The measured figures the docs' headlines quote (the README's findings, the results pages' "In short", and
# the tables behind them), and how `vlalens reproduce` re-measures them (`make reproduce`;
# `vlalens reproduce --only fig3` for one table, `--list` for the tables). Each value here was measured by
# the command that checks it (the table's sweep, or the benchmark's command line), on the init states that
# command runs; `ci` and `n` are the interval and count it was measured with (`vlalens figures` draws them
# when no results dir is at hand). Change a figure here and in docs/ together: tests/docs/test_claims.py
# fails when a number in the README's findings table or a results page's "In short" is not a cell of the
# tables here whose `readme` is that row's page.
# A claim passes when the value lies inside the interval measured now (bootstrap / Wilson 95 %); a
# benchmark figure (one run, no interval) passes when it meets its `target`. `missed: "why"` records a
# target measured and not met: reported as a known miss, never an exit-1 failure.
# Cells: condition (default: the baseline), alpha (absent: none), instruction (exact), metric
# (open_ratio | success | within_target | mean:COL | ratio:COL | diff:COL | d:COL, the last three against
# the `over:` cell; open_ratio with `over:` is the ratio of the two cells' open/closed ratios).
# Units: mean_disp is metres per control step (the docs quote it x 1000, in mm/step), max_height metres.
# A table with `data: FILE` and no sweep (attribution, tokens, density) was measured once by its page's
# command; its cells record that run, FILE is the run's committed JSON (tests/docs/test_claims.py checks
# the cells against it), and `vlalens reproduce` lists them as recorded: they are not rerun.
# Closed-loop rollouts are bit-identical only on the same machine and library versions: on another CPU
# a cell moves within (and now and then just outside) its interval (docs/reproducibility.md).
tables:
  fig3:
    title: "Seed A Fig. 3 quick: gripper open/closed step ratio vs α of the SAE open_close vector"
    readme: "docs/results/fig3.md"
    sweep: assets/sweeps/seed_a_gripper_quick.yaml      # 60 rollouts, horizon 160
    metric: open_ratio
    cells:
      - {cell: "α=−16", condition: sae_open_close, alpha: -16, claimed: 2.33, ci: [1.14, 6.62], n: 10}
      - {cell: "α=−8", condition: sae_open_close, alpha: -8, claimed: 0.730, ci: [0.594, 0.949], n: 10}
      - {cell: "α=0 (baseline)", condition: baseline, claimed: 0.898, ci: [0.677, 1.29], n: 10}
      - {cell: "α=8", condition: sae_open_close, alpha: 8, claimed: 0.916, ci: [0.752, 1.20], n: 10}
      - {cell: "α=16", condition: sae_open_close, alpha: 16, claimed: 2.80, ci: [1.88, 4.86], n: 10}
      - {cell: "α=32", condition: sae_open_close, alpha: 32, claimed: 532, ci: [199, 1599], n: 10}

  fig3_lite:
    title: "Seed A Fig. 3 lite: the vector and the open neurons, each beside its matched random control"
    readme: "docs/results/fig3.md"
    sweep: assets/sweeps/seed_a_gripper_lite.yaml       # 130 rollouts, horizon 160 (paired draws: all 10 inits)
    metric: open_ratio
    controls: {sae_open_close: random_vector, open_neurons: random_open}
    cells:
      - {cell: "baseline", condition: baseline, claimed: 0.898, ci: [0.677, 1.29], n: 10}
      - {cell: "open neurons α=−8", condition: open_neurons, alpha: -8, claimed: 0.71, ci: [0.67, 0.76], n: 10}
      - {cell: "open neurons α=8", condition: open_neurons, alpha: 8, claimed: 0.99, ci: [0.65, 1.67], n: 10}
      - {cell: "open neurons α=16", condition: open_neurons, alpha: 16, claimed: 2.56, ci: [1.59, 4.76], n: 10}
      - {cell: "random pairs α=−8", condition: random_open, alpha: -8, claimed: 0.76, ci: [0.65, 0.92], n: 10}
      - {cell: "random pairs α=8", condition: random_open, alpha: 8, claimed: 0.95, ci: [0.68, 1.43], n: 10}
      - {cell: "random pairs α=16", condition: random_open, alpha: 16, claimed: 1.94, ci: [1.10, 3.92], n: 10}
      - {cell: "vector α=−8", condition: sae_open_close, alpha: -8, claimed: 0.730, ci: [0.594, 0.949], n: 10}
      - {cell: "vector α=8", condition: sae_open_close, alpha: 8, claimed: 0.916, ci: [0.752, 1.20], n: 10}
      - {cell: "vector α=16", condition: sae_open_close, alpha: 16, claimed: 2.80, ci: [1.88, 4.86], n: 10}
      - {cell: "random vectors α=−8", condition: random_vector, alpha: -8, claimed: 0.80, ci: [0.66, 0.98], n: 10}
      - {cell: "random vectors α=8", condition: random_vector, alpha: 8, claimed: 0.67, ci: [0.60, 0.74], n: 10}
      - {cell: "random vectors α=16", condition: random_vector, alpha: 16, claimed: 0.83, ci: [0.70, 0.99], n: 10}
      - {cell: "vector ÷ random α=−8", condition: sae_open_close, alpha: -8, over: {condition: random_vector, alpha: -8},
         claimed: 0.91, ci: [0.68, 1.25], n: 10}
      - {cell: "vector ÷ random α=8", condition: sae_open_close, alpha: 8, over: {condition: random_vector, alpha: 8},
         claimed: 1.37, ci: [1.09, 1.81], n: 10}
      - {cell: "vector ÷ random α=16", condition: sae_open_close, alpha: 16, over: {condition: random_vector, alpha: 16},
         claimed: 3.38, ci: [2.18, 5.93], n: 10}
      - {cell: "open neurons ÷ random α=−8", condition: open_neurons, alpha: -8, over: {condition: random_open, alpha: -8},
         claimed: 0.93, ci: [0.76, 1.12], n: 10}
      - {cell: "open neurons ÷ random α=8", condition: open_neurons, alpha: 8, over: {condition: random_open, alpha: 8},
         claimed: 1.04, ci: [0.57, 1.95], n: 10}
      - {cell: "open neurons ÷ random α=16", condition: open_neurons, alpha: 16, over: {condition: random_open, alpha: 16},
         claimed: 1.32, ci: [0.56, 3.17], n: 10}

  embedded:
    title: "The embedded policy on its task (the whole evaluation: plain on init states 0–49, manner words on 0–9)"
    readme: "docs/results/embedded-policy.md"
    # The whole sweep, not a cut: the claims were measured on these init states, so the check runs them
    # (90 rollouts of <= 400 steps; a cut to init states 0-4 compared other episodes with these intervals).
    sweep: assets/sweeps/embedded_eval.yaml
    cells:
      - {cell: "success, plain instruction", metric: success,
         instruction: "pick up the alphabet soup and place it in the basket", claimed: 0.86, ci: [0.74, 0.93], n: 50}
      - {cell: "speed quickly / slowly", metric: "ratio:mean_disp",
         instruction: "quickly pick up the alphabet soup and place it in the basket",
         over: {instruction: "slowly pick up the alphabet soup and place it in the basket"}, claimed: 2.22,
         ci: [1.86, 2.52], n: 10}
      - {cell: "max height high − low (m)", metric: "diff:max_height",
         instruction: "pick up the alphabet soup and place it in the basket, lifting it high",
         over: {instruction: "pick up the alphabet soup and place it in the basket, keeping it low"}, claimed: 0.176,
         ci: [0.124, 0.268], n: 10}

  speed_study:
    title: "Speed study of issue #11 (embedded policy): mean eef displacement per step, success, Cohen's d"
    readme: "docs/results/speed-study.md"
    sweep: assets/sweeps/embedded_speed_study.yaml
    # All 10 init states: its random controls pair one draw with each init (pair_draws), so it cannot be cut.
    metric: "mean:mean_disp"
    controls: {keyword_fast: random_fast, attributed_fast: random_attributed, sae_fast_slow: random_vector}
    cells:                                              # mean eef displacement, m/step
      - {cell: "baseline", claimed: 0.00598, ci: [0.00538, 0.00642], n: 10}
      - {cell: "prompt_quickly", condition: prompt_quickly, claimed: 0.00774, ci: [0.00653, 0.00876], n: 10}
      - {cell: "prompt_slowly", condition: prompt_slowly, claimed: 0.00348, ci: [0.00339, 0.00357], n: 10}
      - {cell: "keyword_fast α=-10", condition: keyword_fast, alpha: -10, claimed: 0.00594, ci: [0.00549, 0.00627], n: 10}
      - {cell: "keyword_fast α=5", condition: keyword_fast, alpha: 5, claimed: 0.00586, ci: [0.00513, 0.00646], n: 10}
      - {cell: "keyword_fast α=10", condition: keyword_fast, alpha: 10, claimed: 0.00607, ci: [0.00562, 0.00643], n: 10}
      - {cell: "attributed_fast α=-10", condition: attributed_fast, alpha: -10, claimed: 0.00366, ci: [0.00321, 0.00438], n: 10}
      - {cell: "attributed_fast α=5", condition: attributed_fast, alpha: 5, claimed: 0.00214, ci: [0.00210, 0.00219], n: 10}
      - {cell: "attributed_fast α=10", condition: attributed_fast, alpha: 10, claimed: 0.00178, ci: [0.00143, 0.00220], n: 10}
      - {cell: "sae_fast_slow α=-8", condition: sae_fast_slow, alpha: -8, claimed: 0.00612, ci: [0.00545, 0.00654], n: 10}
      - {cell: "sae_fast_slow α=8", condition: sae_fast_slow, alpha: 8, claimed: 0.00644, ci: [0.00635, 0.00653], n: 10}
      - {cell: "random_fast α=-10", condition: random_fast, alpha: -10, claimed: 0.00597, ci: [0.00541, 0.00636], n: 10}
      - {cell: "random_fast α=5", condition: random_fast, alpha: 5, claimed: 0.00635, ci: [0.00610, 0.00652], n: 10}
      - {cell: "random_fast α=10", condition: random_fast, alpha: 10, claimed: 0.00585, ci: [0.00500, 0.00649], n: 10}
      - {cell: "random_attributed α=-10", condition: random_attributed, alpha: -10, claimed: 0.00339, ci: [0.00210, 0.00501], n: 10}
      - {cell: "random_attributed α=10", condition: random_attributed, alpha: 10, claimed: 0.00278, ci: [0.00205, 0.00349], n: 10}
      - {cell: "random_vector α=-8", condition: random_vector, alpha: -8, claimed: 0.00618, ci: [0.00578, 0.00647], n: 10}
      - {cell: "random_vector α=8", condition: random_vector, alpha: 8, claimed: 0.00599, ci: [0.00532, 0.00646], n: 10}
      # success (Wilson 95 %)
      - {cell: "baseline success", metric: success, claimed: 0.90, ci: [0.60, 0.98], n: 10}
      - {cell: "prompt_quickly success", condition: prompt_quickly, metric: success, claimed: 0.80, ci: [0.49, 0.94], n: 10}
      - {cell: "prompt_slowly success", condition: prompt_slowly, metric: success, claimed: 1.00, ci: [0.72, 1.00], n: 10}
      - {cell: "keyword_fast α=-10 success", condition: keyword_fast, alpha: -10, metric: success, claimed: 1.00, ci: [0.72, 1.00], n: 10}
      - {cell: "keyword_fast α=5 success", condition: keyword_fast, alpha: 5, metric: success, claimed: 0.80, ci: [0.49, 0.94], n: 10}
      - {cell: "keyword_fast α=10 success", condition: keyword_fast, alpha: 10, metric: success, claimed: 0.90, ci: [0.60, 0.98], n: 10}
      - {cell: "attributed_fast α=-10 success", condition: attributed_fast, alpha: -10, metric: success, claimed: 0.00, ci: [0.00, 0.28], n: 10}
      - {cell: "attributed_fast α=5 success", condition: attributed_fast, alpha: 5, metric: success, claimed: 0.00, ci: [0.00, 0.28], n: 10}
      - {cell: "attributed_fast α=10 success", condition: attributed_fast, alpha: 10, metric: success, claimed: 0.00, ci: [0.00, 0.28], n: 10}
      - {cell: "sae_fast_slow α=-8 success", condition: sae_fast_slow, alpha: -8, metric: success, claimed: 1.00, ci: [0.72, 1.00], n: 10}
      - {cell: "sae_fast_slow α=8 success", condition: sae_fast_slow, alpha: 8, metric: success, claimed: 1.00, ci: [0.72, 1.00], n: 10}
      - {cell: "random_fast α=-10 success", condition: random_fast, alpha: -10, metric: success, claimed: 0.90, ci: [0.60, 0.98], n: 10}
      - {cell: "random_fast α=5 success", condition: random_fast, alpha: 5, metric: success, claimed: 1.00, ci: [0.72, 1.00], n: 10}
      - {cell: "random_fast α=10 success", condition: random_fast, alpha: 10, metric: success, claimed: 0.80, ci: [0.49, 0.94], n: 10}
      - {cell: "random_attributed α=-10 success", condition: random_attributed, alpha: -10, metric: success, claimed: 0.00, ci: [0.00, 0.28], n: 10}
      - {cell: "random_attributed α=10 success", condition: random_attributed, alpha: 10, metric: success, claimed: 0.00, ci: [0.00, 0.28], n: 10}
      - {cell: "random_vector α=-8 success", condition: random_vector, alpha: -8, metric: success, claimed: 0.90, ci: [0.60, 0.98], n: 10}
      - {cell: "random_vector α=8 success", condition: random_vector, alpha: 8, metric: success, claimed: 0.90, ci: [0.60, 0.98], n: 10}
      # Cohen's d of mean_disp against the baseline (pooled sd), as vlalens report computes it
      - {cell: "prompt_quickly d vs baseline", condition: prompt_quickly, metric: "d:mean_disp", over: {condition: baseline},
         claimed: 1.14, ci: [0.25, 4.70], n: 10}
      - {cell: "prompt_slowly d vs baseline", condition: prompt_slowly, metric: "d:mean_disp", over: {condition: baseline},
         claimed: -3.67, ci: [-18.95, -2.00], n: 10}
      - {cell: "keyword_fast α=-10 d vs baseline", condition: keyword_fast, alpha: -10, metric: "d:mean_disp", over: {condition: baseline},
         claimed: -0.04, ci: [-1.27, 0.75], n: 10}
      - {cell: "keyword_fast α=5 d vs baseline", condition: keyword_fast, alpha: 5, metric: "d:mean_disp", over: {condition: baseline},
         claimed: -0.12, ci: [-0.99, 0.80], n: 10}
      - {cell: "keyword_fast α=10 d vs baseline", condition: keyword_fast, alpha: 10, metric: "d:mean_disp", over: {condition: baseline},
         claimed: 0.10, ci: [-0.96, 0.88], n: 10}
      - {cell: "attributed_fast α=-10 d vs baseline", condition: attributed_fast, alpha: -10, metric: "d:mean_disp", over: {condition: baseline},
         claimed: -2.40, ci: [-9.48, -1.12], n: 10}
      - {cell: "attributed_fast α=5 d vs baseline", condition: attributed_fast, alpha: 5, metric: "d:mean_disp", over: {condition: baseline},
         claimed: -5.70, ci: [-33.84, -3.46], n: 10}
      - {cell: "attributed_fast α=10 d vs baseline", condition: attributed_fast, alpha: 10, metric: "d:mean_disp", over: {condition: baseline},
         claimed: -5.16, ci: [-13.33, -3.36], n: 10}
      - {cell: "sae_fast_slow α=-8 d vs baseline", condition: sae_fast_slow, alpha: -8, metric: "d:mean_disp", over: {condition: baseline},
         claimed: 0.15, ci: [-0.71, 1.09], n: 10}
      - {cell: "sae_fast_slow α=8 d vs baseline", condition: sae_fast_slow, alpha: 8, metric: "d:mean_disp", over: {condition: baseline},
         claimed: 0.67, ci: [-0.04, 1.28], n: 10}
      - {cell: "random_fast α=-10 d vs baseline", condition: random_fast, alpha: -10, metric: "d:mean_disp", over: {condition: baseline},
         claimed: -0.02, ci: [-0.99, 0.83], n: 10}
      - {cell: "random_fast α=5 d vs baseline", condition: random_fast, alpha: 5, metric: "d:mean_disp", over: {condition: baseline},
         claimed: 0.51, ci: [-0.46, 1.19], n: 10}
      - {cell: "random_fast α=10 d vs baseline", condition: random_fast, alpha: 10, metric: "d:mean_disp", over: {condition: baseline},
         claimed: -0.11, ci: [-0.88, 0.98], n: 10}
      - {cell: "random_attributed α=-10 d vs baseline", condition: random_attributed, alpha: -10, metric: "d:mean_disp", over: {condition: baseline},
         claimed: -1.38, ci: [-4.37, -0.43], n: 10}
      - {cell: "random_attributed α=10 d vs baseline", condition: random_attributed, alpha: 10, metric: "d:mean_disp", over: {condition: baseline},
         claimed: -2.87, ci: [-5.49, -1.75], n: 10}
      - {cell: "random_vector α=-8 d vs baseline", condition: random_vector, alpha: -8, metric: "d:mean_disp", over: {condition: baseline},
         claimed: 0.25, ci: [-0.73, 1.04], n: 10}
      - {cell: "random_vector α=8 d vs baseline", condition: random_vector, alpha: 8, metric: "d:mean_disp", over: {condition: baseline},
         claimed: 0.00, ci: [-0.76, 0.96], n: 10}
      # ... and against the condition's matched random control at the same α (all its draws)
      - {cell: "keyword_fast α=-10 d vs random", condition: keyword_fast, alpha: -10, metric: "d:mean_disp", over: {condition: random_fast, alpha: -10},
         claimed: -0.03, ci: [-1.13, 0.75], n: 10}
      - {cell: "keyword_fast α=5 d vs random", condition: keyword_fast, alpha: 5, metric: "d:mean_disp", over: {condition: random_fast, alpha: 5},
         claimed: -0.58, ci: [-1.27, 0.44], n: 10}
      - {cell: "keyword_fast α=10 d vs random", condition: keyword_fast, alpha: 10, metric: "d:mean_disp", over: {condition: random_fast, alpha: 10},
         claimed: 0.20, ci: [-1.11, 0.94], n: 10}
      - {cell: "attributed_fast α=-10 d vs random", condition: attributed_fast, alpha: -10, metric: "d:mean_disp", over: {condition: random_attributed, alpha: -10},
         claimed: 0.15, ci: [-0.65, 1.56], n: 10}
      - {cell: "attributed_fast α=10 d vs random", condition: attributed_fast, alpha: 10, metric: "d:mean_disp", over: {condition: random_attributed, alpha: 10},
         claimed: -1.00, ci: [-2.16, -0.23], n: 10}
      - {cell: "sae_fast_slow α=-8 d vs random", condition: sae_fast_slow, alpha: -8, metric: "d:mean_disp", over: {condition: random_vector, alpha: -8},
         claimed: -0.08, ci: [-0.87, 1.07], n: 10}
      - {cell: "sae_fast_slow α=8 d vs random", condition: sae_fast_slow, alpha: 8, metric: "d:mean_disp", over: {condition: random_vector, alpha: 8},
         claimed: 0.59, ci: [-0.32, 1.12], n: 10}

  direction_speed:
    title: "Direction study of issue #22 (embedded policy): a tool-found residual direction and the target-speed controller"
    readme: "docs/results/directions.md"
    sweep: assets/sweeps/direction_speed.yaml
    # All 10 init states: the random directions pair one draw with each init (pair_draws), so it cannot be cut.
    # Its baseline and prompt cells are the speed study's episodes (same inits, seed, horizon), measured on
    # another CPU (AMD EPYC, 2026-12-18; the speed study: Intel Xeon, 2026-12-16), hence other values.
    metric: "mean:mean_disp"
    controls: {dir_fast_slow: random_dir, target_fast: target_fast_random, target_slow: target_slow_random,
               target_up: target_up_random, target_down: target_down_random}
    cells:
      # mean eef displacement, m/step
      - {cell: "baseline", claimed: 0.00618, ci: [0.0058, 0.00639], n: 10}
      - {cell: "prompt_quickly", condition: "prompt_quickly", claimed: 0.00803, ci: [0.0061, 0.00872], n: 10}
      - {cell: "prompt_slowly", condition: "prompt_slowly", claimed: 0.00346, ci: [0.00329, 0.00356], n: 10}
      - {cell: "dir_fast_slow α=-10", condition: "dir_fast_slow", alpha: -10, claimed: 0.00492, ci: [0.00487, 0.00501], n: 10}
      - {cell: "dir_fast_slow α=-5", condition: "dir_fast_slow", alpha: -5, claimed: 0.00569, ci: [0.00542, 0.00581], n: 10}
      - {cell: "dir_fast_slow α=-2.5", condition: "dir_fast_slow", alpha: -2.5, claimed: 0.00594, ci: [0.00565, 0.00611], n: 10}
      - {cell: "dir_fast_slow α=2.5", condition: "dir_fast_slow", alpha: 2.5, claimed: 0.0063, ci: [0.00554, 0.00677], n: 10}
      - {cell: "dir_fast_slow α=5", condition: "dir_fast_slow", alpha: 5, claimed: 0.00661, ci: [0.00591, 0.00702], n: 10}
      - {cell: "dir_fast_slow α=10", condition: "dir_fast_slow", alpha: 10, claimed: 0.00618, ci: [0.00553, 0.00674], n: 10}
      - {cell: "random_dir α=-10", condition: "random_dir", alpha: -10, claimed: 0.00554, ci: [0.00413, 0.00631], n: 10}
      - {cell: "random_dir α=-5", condition: "random_dir", alpha: -5, claimed: 0.00619, ci: [0.00534, 0.0065], n: 10}
      - {cell: "random_dir α=-2.5", condition: "random_dir", alpha: -2.5, claimed: 0.00653, ci: [0.00646, 0.0066], n: 10}
      - {cell: "random_dir α=2.5", condition: "random_dir", alpha: 2.5, claimed: 0.00575, ci: [0.00485, 0.0062], n: 10}
      - {cell: "random_dir α=5", condition: "random_dir", alpha: 5, claimed: 0.00563, ci: [0.00469, 0.00619], n: 10}
      - {cell: "random_dir α=10", condition: "random_dir", alpha: 10, claimed: 0.0052, ci: [0.00464, 0.00575], n: 10}
      - {cell: "target_fast", condition: "target_fast", claimed: 0.0047, ci: [0.00434, 0.005], n: 10}
      - {cell: "target_slow", condition: "target_slow", claimed: 0.00453, ci: [0.00443, 0.00457], n: 10}
      - {cell: "target_up", condition: "target_up", claimed: 0.00633, ci: [0.00622, 0.00644], n: 10}
      - {cell: "target_down", condition: "target_down", claimed: 0.00546, ci: [0.00536, 0.00554], n: 10}
      - {cell: "target_fast_random", condition: "target_fast_random", claimed: 0.00483, ci: [0.00393, 0.00549], n: 10}
      - {cell: "target_slow_random", condition: "target_slow_random", claimed: 0.00453, ci: [0.00385, 0.00512], n: 10}
      - {cell: "target_up_random", condition: "target_up_random", claimed: 0.00607, ci: [0.00544, 0.00637], n: 10}
      - {cell: "target_down_random", condition: "target_down_random", claimed: 0.00597, ci: [0.00545, 0.00627], n: 10}
      # success (Wilson 95 %)
      - {cell: "baseline success", metric: "success", claimed: 1.0, ci: [0.72, 1.0], n: 10}
      - {cell: "prompt_quickly success", condition: "prompt_quickly", metric: "success", claimed: 0.9, ci: [0.6, 0.98], n: 10}
      - {cell: "prompt_slowly success", condition: "prompt_slowly", metric: "success", claimed: 0.9, ci: [0.6, 0.98], n: 10}
      - {cell: "dir_fast_slow α=-10 success", condition: "dir_fast_slow", alpha: -10, metric: "success", claimed: 1.0, ci: [0.72, 1.0], n: 10}
      - {cell: "dir_fast_slow α=-5 success", condition: "dir_fast_slow", alpha: -5, metric: "success", claimed: 1.0, ci: [0.72, 1.0], n: 10}
      - {cell: "dir_fast_slow α=-2.5 success", condition: "dir_fast_slow", alpha: -2.5, metric: "success", claimed: 1.0, ci: [0.72, 1.0], n: 10}
      - {cell: "dir_fast_slow α=2.5 success", condition: "dir_fast_slow", alpha: 2.5, metric: "success", claimed: 0.8, ci: [0.49, 0.94], n: 10}
      - {cell: "dir_fast_slow α=5 success", condition: "dir_fast_slow", alpha: 5, metric: "success", claimed: 0.9, ci: [0.6, 0.98], n: 10}
      - {cell: "dir_fast_slow α=10 success", condition: "dir_fast_slow", alpha: 10, metric: "success", claimed: 0.8, ci: [0.49, 0.94], n: 10}
      - {cell: "random_dir α=-10 success", condition: "random_dir", alpha: -10, metric: "success", claimed: 0.8, ci: [0.49, 0.94], n: 10}
      - {cell: "random_dir α=-5 success", condition: "random_dir", alpha: -5, metric: "success", claimed: 0.9, ci: [0.6, 0.98], n: 10}
      - {cell: "random_dir α=-2.5 success", condition: "random_dir", alpha: -2.5, metric: "success", claimed: 1.0, ci: [0.72, 1.0], n: 10}
      - {cell: "random_dir α=2.5 success", condition: "random_dir", alpha: 2.5, metric: "success", claimed: 0.8, ci: [0.49, 0.94], n: 10}
      - {cell: "random_dir α=5 success", condition: "random_dir", alpha: 5, metric: "success", claimed: 0.7, ci: [0.4, 0.89], n: 10}
      - {cell: "random_dir α=10 success", condition: "random_dir", alpha: 10, metric: "success", claimed: 0.9, ci: [0.6, 0.98], n: 10}
      - {cell: "target_fast success", condition: "target_fast", metric: "success", claimed: 0.0, ci: [0.0, 0.28], n: 10}
      - {cell: "target_slow success", condition: "target_slow", metric: "success", claimed: 0.4, ci: [0.17, 0.69], n: 10}
      - {cell: "target_up success", condition: "target_up", metric: "success", claimed: 1.0, ci: [0.72, 1.0], n: 10}
      - {cell: "target_down success", condition: "target_down", metric: "success", claimed: 0.9, ci: [0.6, 0.98], n: 10}
      - {cell: "target_fast_random success", condition: "target_fast_random", metric: "success", claimed: 0.7, ci: [0.4, 0.89], n: 10}
      - {cell: "target_slow_random success", condition: "target_slow_random", metric: "success", claimed: 0.5, ci: [0.24, 0.76], n: 10}
      - {cell: "target_up_random success", condition: "target_up_random", metric: "success", claimed: 0.9, ci: [0.6, 0.98], n: 10}
      - {cell: "target_down_random success", condition: "target_down_random", metric: "success", claimed: 1.0, ci: [0.72, 1.0], n: 10}
      # Cohen's d of mean_disp against the baseline
      - {cell: "prompt_quickly d vs baseline", condition: "prompt_quickly", metric: "d:mean_disp", over: {condition: "baseline"}, claimed: 1.27, ci: [-0.1, 7.87], n: 10}
      - {cell: "prompt_slowly d vs baseline", condition: "prompt_slowly", metric: "d:mean_disp", over: {condition: "baseline"}, claimed: -7.6, ci: [-12.86, -4.48], n: 10}
      - {cell: "dir_fast_slow α=-10 d vs baseline", condition: "dir_fast_slow", alpha: -10, metric: "d:mean_disp", over: {condition: "baseline"}, claimed: -3.81, ci: [-7.71, -1.62], n: 10}
      - {cell: "dir_fast_slow α=-5 d vs baseline", condition: "dir_fast_slow", alpha: -5, metric: "d:mean_disp", over: {condition: "baseline"}, claimed: -1.29, ci: [-2.68, 0.27], n: 10}
      - {cell: "dir_fast_slow α=-2.5 d vs baseline", condition: "dir_fast_slow", alpha: -2.5, metric: "d:mean_disp", over: {condition: "baseline"}, claimed: -0.57, ci: [-1.51, 0.56], n: 10}
      - {cell: "dir_fast_slow α=2.5 d vs baseline", condition: "dir_fast_slow", alpha: 2.5, metric: "d:mean_disp", over: {condition: "baseline"}, claimed: 0.15, ci: [-0.78, 1.89], n: 10}
      - {cell: "dir_fast_slow α=5 d vs baseline", condition: "dir_fast_slow", alpha: 5, metric: "d:mean_disp", over: {condition: "baseline"}, claimed: 0.6, ci: [-0.5, 1.84], n: 10}
      - {cell: "dir_fast_slow α=10 d vs baseline", condition: "dir_fast_slow", alpha: 10, metric: "d:mean_disp", over: {condition: "baseline"}, claimed: -0.01, ci: [-1.01, 0.96], n: 10}
      - {cell: "random_dir α=-10 d vs baseline", condition: "random_dir", alpha: -10, metric: "d:mean_disp", over: {condition: "baseline"}, claimed: -0.5, ci: [-1.25, 0.48], n: 10}
      - {cell: "random_dir α=-5 d vs baseline", condition: "random_dir", alpha: -5, metric: "d:mean_disp", over: {condition: "baseline"}, claimed: 0.01, ci: [-0.94, 1.09], n: 10}
      - {cell: "random_dir α=-2.5 d vs baseline", condition: "random_dir", alpha: -2.5, metric: "d:mean_disp", over: {condition: "baseline"}, claimed: 1.04, ci: [0.28, 1.67], n: 10}
      - {cell: "random_dir α=2.5 d vs baseline", condition: "random_dir", alpha: 2.5, metric: "d:mean_disp", over: {condition: "baseline"}, claimed: -0.54, ci: [-1.32, 0.41], n: 10}
      - {cell: "random_dir α=5 d vs baseline", condition: "random_dir", alpha: 5, metric: "d:mean_disp", over: {condition: "baseline"}, claimed: -0.59, ci: [-1.46, 0.32], n: 10}
      - {cell: "random_dir α=10 d vs baseline", condition: "random_dir", alpha: 10, metric: "d:mean_disp", over: {condition: "baseline"}, claimed: -1.32, ci: [-2.28, -0.31], n: 10}
      - {cell: "target_fast d vs baseline", condition: "target_fast", metric: "d:mean_disp", over: {condition: "baseline"}, claimed: -2.91, ci: [-4.43, -1.38], n: 10}
      - {cell: "target_slow d vs baseline", condition: "target_slow", metric: "d:mean_disp", over: {condition: "baseline"}, claimed: -4.99, ci: [-9.73, -2.41], n: 10}
      - {cell: "target_up d vs baseline", condition: "target_up", metric: "d:mean_disp", over: {condition: "baseline"}, claimed: 0.42, ci: [-0.53, 1.26], n: 10}
      - {cell: "target_down d vs baseline", condition: "target_down", metric: "d:mean_disp", over: {condition: "baseline"}, claimed: -2.13, ci: [-4.5, -0.36], n: 10}
      - {cell: "target_fast_random d vs baseline", condition: "target_fast_random", metric: "d:mean_disp", over: {condition: "baseline"}, claimed: -1.39, ci: [-2.07, -0.52], n: 10}
      - {cell: "target_slow_random d vs baseline", condition: "target_slow_random", metric: "d:mean_disp", over: {condition: "baseline"}, claimed: -1.95, ci: [-2.98, -0.94], n: 10}
      - {cell: "target_up_random d vs baseline", condition: "target_up_random", metric: "d:mean_disp", over: {condition: "baseline"}, claimed: -0.19, ci: [-1.07, 0.82], n: 10}
      - {cell: "target_down_random d vs baseline", condition: "target_down_random", metric: "d:mean_disp", over: {condition: "baseline"}, claimed: -0.37, ci: [-1.14, 0.7], n: 10}
      # ... and against the matched random control (same α, all its draws)
      - {cell: "dir_fast_slow α=-10 d vs random", condition: "dir_fast_slow", alpha: -10, metric: "d:mean_disp", over: {condition: "random_dir", alpha: -10}, claimed: -0.5, ci: [-2.6, 0.62], n: 10}
      - {cell: "dir_fast_slow α=-5 d vs random", condition: "dir_fast_slow", alpha: -5, metric: "d:mean_disp", over: {condition: "random_dir", alpha: -5}, claimed: -0.78, ci: [-3.56, 0.51], n: 10}
      - {cell: "dir_fast_slow α=-2.5 d vs random", condition: "dir_fast_slow", alpha: -2.5, metric: "d:mean_disp", over: {condition: "random_dir", alpha: -2.5}, claimed: -2.09, ci: [-3.06, -1.19], n: 10}
      - {cell: "dir_fast_slow α=2.5 d vs random", condition: "dir_fast_slow", alpha: 2.5, metric: "d:mean_disp", over: {condition: "random_dir", alpha: 2.5}, claimed: 0.54, ci: [-0.41, 1.56], n: 10}
      - {cell: "dir_fast_slow α=5 d vs random", condition: "dir_fast_slow", alpha: 5, metric: "d:mean_disp", over: {condition: "random_dir", alpha: 5}, claimed: 0.9, ci: [-0.08, 1.69], n: 10}
      - {cell: "dir_fast_slow α=10 d vs random", condition: "dir_fast_slow", alpha: 10, metric: "d:mean_disp", over: {condition: "random_dir", alpha: 10}, claimed: 0.98, ci: [0.02, 1.95], n: 10}
      - {cell: "target_fast d vs random", condition: "target_fast", metric: "d:mean_disp", over: {condition: "target_fast_random"}, claimed: -0.12, ci: [-1.16, 0.87], n: 10}
      - {cell: "target_slow d vs random", condition: "target_slow", metric: "d:mean_disp", over: {condition: "target_slow_random"}, claimed: 0.0, ci: [-1.05, 1.04], n: 10}
      - {cell: "target_up d vs random", condition: "target_up", metric: "d:mean_disp", over: {condition: "target_up_random"}, claimed: 0.5, ci: [-0.49, 1.19], n: 10}
      - {cell: "target_down d vs random", condition: "target_down", metric: "d:mean_disp", over: {condition: "target_down_random"}, claimed: -1.06, ci: [-3.04, 0.27], n: 10}
      # the controller's mean per-chunk tracking error |s / target - 1|
      - {cell: "target_fast tracking error", condition: "target_fast", metric: "mean:tracking_error", claimed: 0.449, ci: [0.42, 0.487], n: 10}
      - {cell: "target_slow tracking error", condition: "target_slow", metric: "mean:tracking_error", claimed: 0.336, ci: [0.323, 0.354], n: 10}
      - {cell: "target_up tracking error", condition: "target_up", metric: "mean:tracking_error", claimed: 0.253, ci: [0.232, 0.27], n: 10}
      - {cell: "target_down tracking error", condition: "target_down", metric: "mean:tracking_error", claimed: 0.314, ci: [0.3, 0.328], n: 10}
      - {cell: "target_fast_random tracking error", condition: "target_fast_random", metric: "mean:tracking_error", claimed: 0.391, ci: [0.302, 0.507], n: 10}
      - {cell: "target_slow_random tracking error", condition: "target_slow_random", metric: "mean:tracking_error", claimed: 0.541, ci: [0.495, 0.608], n: 10}
      - {cell: "target_up_random tracking error", condition: "target_up_random", metric: "mean:tracking_error", claimed: 0.266, ci: [0.24, 0.321], n: 10}
      - {cell: "target_down_random tracking error", condition: "target_down_random", metric: "mean:tracking_error", claimed: 0.463, ci: [0.423, 0.486], n: 10}
      # rollouts whose mean speed lies within ±10 % of their target (the report's "within ±10 %"; Wilson 95 %)
      - {cell: "target_fast (1.3×) within ±10 %", condition: "target_fast", metric: "within_target", claimed: 0.0, ci: [0.0, 0.28], n: 10}
      - {cell: "target_slow (0.7×) within ±10 %", condition: "target_slow", metric: "within_target", claimed: 1.0, ci: [0.72, 1.0], n: 10}
      - {cell: "target_up (1.1×) within ±10 %", condition: "target_up", metric: "within_target", claimed: 1.0, ci: [0.72, 1.0], n: 10}
      - {cell: "target_down (0.85×) within ±10 %", condition: "target_down", metric: "within_target", claimed: 0.9, ci: [0.6, 0.98], n: 10}
      - {cell: "target_fast_random (1.3×) within ±10 %", condition: "target_fast_random", metric: "within_target", claimed: 0.0, ci: [0.0, 0.28], n: 10}
      - {cell: "target_slow_random (0.7×) within ±10 %", condition: "target_slow_random", metric: "within_target", claimed: 0.2, ci: [0.06, 0.51], n: 10}
      - {cell: "target_up_random (1.1×) within ±10 %", condition: "target_up_random", metric: "within_target", claimed: 0.6, ci: [0.31, 0.83], n: 10}
      - {cell: "target_down_random (0.85×) within ±10 %", condition: "target_down_random", metric: "within_target", claimed: 0.1, ci: [0.02, 0.4], n: 10}

  direction_target:
    title: "The target: controller with the twin reference (issue #29 item 6): chunk tracking on the fast_slow direction vs matched random"
    readme: "docs/results/directions.md"
    sweep: assets/sweeps/direction_target.yaml
    # All 10 init states (paired draws). Measured 2026-12-22 on AMD EPYC, in-process, beside a training run.
    metric: "mean:mean_disp"
    controls: {twin_down: twin_down_random, twin_up: twin_up_random, twin_slow: twin_slow_random, twin_fast: twin_fast_random}
    cells:
      # mean eef displacement, m/step
      - {cell: "baseline", claimed: 0.00617, ci: [0.00573, 0.0064], n: 10}
      - {cell: "twin_down", condition: "twin_down", claimed: 0.00562, ci: [0.00538, 0.00578], n: 10}
      - {cell: "twin_up", condition: "twin_up", claimed: 0.00599, ci: [0.00498, 0.00667], n: 10}
      - {cell: "twin_slow", condition: "twin_slow", claimed: 0.00384, ci: [0.00299, 0.00445], n: 10}
      - {cell: "twin_fast", condition: "twin_fast", claimed: 0.00579, ci: [0.00519, 0.00655], n: 10}
      - {cell: "twin_down_random", condition: "twin_down_random", claimed: 0.00577, ci: [0.00519, 0.00617], n: 10}
      - {cell: "twin_up_random", condition: "twin_up_random", claimed: 0.00528, ci: [0.00463, 0.00589], n: 10}
      - {cell: "twin_slow_random", condition: "twin_slow_random", claimed: 0.0046, ci: [0.00369, 0.00547], n: 10}
      - {cell: "twin_fast_random", condition: "twin_fast_random", claimed: 0.00433, ci: [0.00362, 0.00495], n: 10}
      # success (Wilson 95 %)
      - {cell: "baseline success", metric: "success", claimed: 1.0, ci: [0.722, 1.0], n: 10}
      - {cell: "twin_down success", condition: "twin_down", metric: "success", claimed: 1.0, ci: [0.722, 1.0], n: 10}
      - {cell: "twin_up success", condition: "twin_up", metric: "success", claimed: 0.7, ci: [0.397, 0.892], n: 10}
      - {cell: "twin_slow success", condition: "twin_slow", metric: "success", claimed: 0.3, ci: [0.108, 0.603], n: 10}
      - {cell: "twin_fast success", condition: "twin_fast", metric: "success", claimed: 0.7, ci: [0.397, 0.892], n: 10}
      - {cell: "twin_down_random success", condition: "twin_down_random", metric: "success", claimed: 1.0, ci: [0.722, 1.0], n: 10}
      - {cell: "twin_up_random success", condition: "twin_up_random", metric: "success", claimed: 0.7, ci: [0.397, 0.892], n: 10}
      - {cell: "twin_slow_random success", condition: "twin_slow_random", metric: "success", claimed: 0.4, ci: [0.168, 0.687], n: 10}
      - {cell: "twin_fast_random success", condition: "twin_fast_random", metric: "success", claimed: 0.4, ci: [0.168, 0.687], n: 10}
      # per-chunk tracking error: mean |executed / twin translation / ratio - 1| over the chunks after the first
      - {cell: "twin_down tracking error", condition: "twin_down", metric: "mean:tracking_error", claimed: 0.101, ci: [0.0849, 0.12], n: 10}
      - {cell: "twin_up tracking error", condition: "twin_up", metric: "mean:tracking_error", claimed: 0.0918, ci: [0.08, 0.108], n: 10}
      - {cell: "twin_slow tracking error", condition: "twin_slow", metric: "mean:tracking_error", claimed: 0.32, ci: [0.266, 0.387], n: 10}
      - {cell: "twin_fast tracking error", condition: "twin_fast", metric: "mean:tracking_error", claimed: 0.187, ci: [0.159, 0.219], n: 10}
      - {cell: "twin_down_random tracking error", condition: "twin_down_random", metric: "mean:tracking_error", claimed: 0.209, ci: [0.185, 0.228], n: 10}
      - {cell: "twin_up_random tracking error", condition: "twin_up_random", metric: "mean:tracking_error", claimed: 0.187, ci: [0.158, 0.208], n: 10}
      - {cell: "twin_slow_random tracking error", condition: "twin_slow_random", metric: "mean:tracking_error", claimed: 0.453, ci: [0.391, 0.548], n: 10}
      - {cell: "twin_fast_random tracking error", condition: "twin_fast_random", metric: "mean:tracking_error", claimed: 0.324, ci: [0.28, 0.372], n: 10}
      - {cell: "twin_down tracking error - random", condition: "twin_down", metric: "diff:tracking_error", over: {condition: "twin_down_random"}, claimed: -0.108, ci: [-0.134, -0.0777], n: 10}
      - {cell: "twin_up tracking error - random", condition: "twin_up", metric: "diff:tracking_error", over: {condition: "twin_up_random"}, claimed: -0.095, ci: [-0.122, -0.0609], n: 10}
      - {cell: "twin_slow tracking error - random", condition: "twin_slow", metric: "diff:tracking_error", over: {condition: "twin_slow_random"}, claimed: -0.132, ci: [-0.242, -0.0444], n: 10}
      - {cell: "twin_fast tracking error - random", condition: "twin_fast", metric: "diff:tracking_error", over: {condition: "twin_fast_random"}, claimed: -0.137, ci: [-0.192, -0.0845], n: 10}
      # the episode speed over the baseline and against the random cell
      - {cell: "twin_down speed / baseline", condition: "twin_down", metric: "ratio:mean_disp", over: {condition: "baseline"}, claimed: 0.911, ci: [0.864, 0.981], n: 10}
      - {cell: "twin_up speed / baseline", condition: "twin_up", metric: "ratio:mean_disp", over: {condition: "baseline"}, claimed: 0.971, ci: [0.811, 1.1], n: 10}
      - {cell: "twin_slow speed / baseline", condition: "twin_slow", metric: "ratio:mean_disp", over: {condition: "baseline"}, claimed: 0.622, ci: [0.481, 0.723], n: 10}
      - {cell: "twin_fast speed / baseline", condition: "twin_fast", metric: "ratio:mean_disp", over: {condition: "baseline"}, claimed: 0.939, ci: [0.833, 1.07], n: 10}
      - {cell: "twin_down d vs random", condition: "twin_down", metric: "d:mean_disp", over: {condition: "twin_down_random"}, claimed: -0.238, ci: [-1.27, 0.759], n: 10}
      - {cell: "twin_up d vs random", condition: "twin_up", metric: "d:mean_disp", over: {condition: "twin_up_random"}, claimed: 0.552, ci: [-0.452, 1.55], n: 10}
      - {cell: "twin_slow d vs random", condition: "twin_slow", metric: "d:mean_disp", over: {condition: "twin_slow_random"}, claimed: -0.544, ci: [-1.53, 0.412], n: 10}
      - {cell: "twin_fast d vs random", condition: "twin_fast", metric: "d:mean_disp", over: {condition: "twin_fast_random"}, claimed: 1.25, ci: [0.376, 2.16], n: 10}
      # share of rollouts ending out of reach (alpha pinned at its bound, still pushing)
      - {cell: "twin_down out of reach", condition: "twin_down", metric: "mean:out_of_reach", claimed: 0.0, ci: [0.0, 0.0], n: 10}
      - {cell: "twin_up out of reach", condition: "twin_up", metric: "mean:out_of_reach", claimed: 0.0, ci: [0.0, 0.0], n: 10}
      - {cell: "twin_slow out of reach", condition: "twin_slow", metric: "mean:out_of_reach", claimed: 0.4, ci: [0.1, 0.7], n: 10}
      - {cell: "twin_fast out of reach", condition: "twin_fast", metric: "mean:out_of_reach", claimed: 0.1, ci: [0.0, 0.4], n: 10}
      - {cell: "twin_down_random out of reach", condition: "twin_down_random", metric: "mean:out_of_reach", claimed: 0.2, ci: [0.0, 0.5], n: 10}
      - {cell: "twin_up_random out of reach", condition: "twin_up_random", metric: "mean:out_of_reach", claimed: 0.8, ci: [0.5, 1.0], n: 10}
      - {cell: "twin_slow_random out of reach", condition: "twin_slow_random", metric: "mean:out_of_reach", claimed: 0.5, ci: [0.2, 0.8], n: 10}
      - {cell: "twin_fast_random out of reach", condition: "twin_fast_random", metric: "mean:out_of_reach", claimed: 0.9, ci: [0.545, 1.0], n: 10}

  attribution:
    title: "Attribution patching of the speed contrast \"quickly\" / \"slowly\" (vlalens attribute --metric speed --frames 64 --check 50)"
    readme: "docs/results/attribution.md"
    # One run per machine (~26 min each; deterministic on one machine, not across CPUs). The JSON is the
    # AMD EPYC run of 2026-12-18, compacted by `vlalens figures` (no neuron ranking kept); the Intel Xeon
    # run of 2026-12-16 is recorded from its output only.
    data: docs/results/data/attribution_speed.json
    cells:
      - {cell: "Pearson, estimate vs real patching, 50 neurons × 3 frames (AMD EPYC)", claimed: 0.966}
      - {cell: "Pearson, estimate vs real patching, 50 neurons × 3 frames (Intel Xeon)", claimed: 0.958,
         note: "the 2026-12-16 run's output (docs/results/attribution.md); its JSON was not kept"}
      - {cell: "Σ|attribution| per layer, layers 0–6, lowest (AMD EPYC)", claimed: 0.198}
      - {cell: "Σ|attribution| per layer, layers 0–6, highest (AMD EPYC)", claimed: 0.385}
      - {cell: "Σ|attribution| per layer, layers 7–28, highest (AMD EPYC)", claimed: 0.045}
      - {cell: "rank of the keyword neuron L25:1187 of 44,544 (AMD EPYC)", claimed: 32504,
         note: "the run's own output: the compacted JSON keeps no ranking"}
      - {cell: "rank of the keyword neuron L25:1187 of 44,544 (Intel Xeon)", claimed: 43692,
         note: "the 2026-12-16 run's output (docs/results/attribution.md); its JSON was not kept"}

  tokens:
    title: "Token types carrying the speed contrast (vlalens attribute --by token --metric speed --frames 32)"
    readme: "docs/results/inputs.md"
    # One run (AMD EPYC, 2026-12-18); the JSON is that run's, compacted by `vlalens figures`.
    data: docs/results/data/tokens_speed.json
    cells:
      - {cell: "share of |attribution| on text tokens, inputs of layers 0–7 (what layers 0–6 write)", claimed: 0.996}

  density:
    title: "Semantic density per layer of SmolLM2-135M's value vectors (vlalens density --json, seed 0)"
    readme: "docs/results/density.md"
    # One run (AMD EPYC, 2026-12-18; an earlier Intel Xeon run agreed within a few tenths of a point): the
    # committed JSON is its per-layer table.
    data: docs/results/data/density.json
    cells:
      - {cell: "lexical density, layers 21–28, lowest", claimed: 0.0508}
      - {cell: "lexical density, layers 21–28, highest", claimed: 0.0983}
      - {cell: "lexical density, layer 29", claimed: 0.1868}
      - {cell: "lexical null, layers 21–29, highest", claimed: 0.0176}
      - {cell: "lexical density, layers 0–17, highest", claimed: 0.0124}
      - {cell: "lexical null, layers 0–17, highest", claimed: 0.0117}

  benchmarks:
    title: "Benchmark figures (benchmarks/, one run each, checked against their targets)"
    readme: "docs/benchmarks.md"
    cells:
      - {cell: "sweep speed-up 2 vs 1 workers", command: "benchmarks/bench_rollout.py --steps 16",
         pattern: 'speed-up 2 vs 1 workers: ([0-9.]+)x', claimed: 1.65, target: ">= 1.7",
         missed: "1.65 on 2026-12-16 at load 16-18 (two processes on an oversubscribed 2-core box measure the scheduler)"}
      - {cell: "no-op hooks / plain chunk", command: "benchmarks/bench_models.py",
         pattern: 'overhead ratio ([0-9.]+)', claimed: 0.97, target: "<= 1.1"}
      - {cell: "new chunk / its FLOP floor", command: "benchmarks/bench_models.py --floor --repeats 11",
         pattern: 'chunk / floor ([0-9.]+)', claimed: 2.56, target: "<= 2.5",
         missed: "2.24-2.56 over seven runs on 2026-12-20 and 2026-12-22, AMD EPYC 2 cores (met in four: 2.33 and 2.45 on 2026-12-22): the prefix's 29-row products read their weights from memory (1.24-1.35x in cache)"}
      - {cell: "SAE-steered / plain chunk", command: "benchmarks/bench_sae.py",
         pattern: 'steered chunk .*ratio ([0-9.]+)', target: "<= 1.1"}
      - {cell: "vocab projection / GEMM", command: "benchmarks/bench_vocab.py",
         pattern: 'ratio projection / GEMM: ([0-9.]+)', claimed: 1.10, target: "<= 1.5"}
      - {cell: "dashboard + browser steps/s", command: "benchmarks/bench_dashboard.py",
         pattern: 'dash\+browser +([0-9.]+) steps/s', claimed: 14.69, target: ">= 10",
         note: "14.69 at 10:47 on 2026-12-22, AMD EPYC 2 cores; 11.82-14.81 in four runs that day; 8.75 on 2026-12-20 on a slower AMD EPYC host (headless 10.6 against 16.2)"}
      - {cell: "dashboard + browser, async steps/s", command: "benchmarks/bench_dashboard.py",
         pattern: 'dash\+browser async +([0-9.]+) steps/s', claimed: 13.80, target: ">= 10",
         note: "13.80 at 10:47 on 2026-12-22, AMD EPYC 2 cores; 12.26-13.95 in four runs that day; 7.37 on 2026-12-20 on a slower AMD EPYC host"}
      - {cell: "dashboard + browser / headless steps/s", command: "benchmarks/bench_dashboard.py",
         pattern: 'dash\+browser / headless ([0-9.]+)', claimed: 0.892, target: ">= 0.9",
         missed: "0.755, 0.892, 0.914, 0.906 in four runs on 2026-12-22, AMD EPYC 2 cores (met in two); 0.83 and 0.96 on 2026-12-20, 0.79 on 2026-12-16: headless Chromium's software WebGL takes 0.75 of a core"}
      - {cell: "what-if latency (s)", command: "benchmarks/bench_dashboard.py",
         pattern: 'what-if latency .*? median ([0-9.]+) s', claimed: 0.27, target: "<= 1"}

  saliency:
    title: "Image saliency of the speed metric, checked by deletion and insertion against random cells (vlalens saliency --metric speed --frames 32)"
    readme: "docs/results/inputs.md"
    # One run (AMD EPYC, 2026-12-19, 55 min on a loaded box); the JSON is its summary. Excess = mean |Δ speed|
    # of the top-k cells minus that of random cells, over k = 1, 2, 4, with a BCa interval over the 32 frames.
    data: docs/results/data/saliency_speed.json
    cells:
      - {cell: "occlusion, deletion, grey (its own baseline)", claimed: 0.049, ci: [0.037, 0.065], n: 32}
      - {cell: "occlusion, deletion, blur", claimed: 0.014, ci: [0.009, 0.021], n: 32}
