# Every measured figure the README quotes, and how `vlalens reproduce` re-measures it (`make reproduce`;
# `vlalens reproduce --only fig3` for one table, `--list` for the tables). Change a figure here and in the
# README together. A claim passes when it lies inside the interval measured now (bootstrap / Wilson
# 95 %); a benchmark ratio (one run, no interval) passes when it meets the README's target.
# Cells: condition (default: the baseline), alpha (absent: none), instruction (exact), metric
# (open_ratio | success | mean:COL | ratio:COL | diff:COL, the last two against the `over:` cell).
tables:
  fig3:
    title: "Seed A Fig. 3 quick: gripper open/closed step ratio vs α of the SAE open_close vector"
    readme: "SAE latent steering"
    sweep: assets/sweeps/seed_a_gripper_quick.yaml      # 60 rollouts, horizon 160
    metric: open_ratio
    cells:
      - {cell: "α=−16", condition: sae_open_close, alpha: -16, claimed: 2.33}
      - {cell: "α=−8", condition: sae_open_close, alpha: -8, claimed: 0.73}
      - {cell: "α=0 (baseline)", condition: baseline, claimed: 0.90}
      - {cell: "α=8", condition: sae_open_close, alpha: 8, claimed: 0.92}
      - {cell: "α=16", condition: sae_open_close, alpha: 16, claimed: 2.80}
      - {cell: "α=32", condition: sae_open_close, alpha: 32, claimed: 532}

  fig3_lite:
    title: "Seed A Fig. 3 lite: the vector and the open neurons, each beside its matched random control"
    readme: "SAE latent steering"
    sweep: assets/sweeps/seed_a_gripper_lite.yaml       # 130 rollouts, horizon 160 (paired draws: all 10 inits)
    metric: open_ratio
    cells:
      - {cell: "open neurons α=−8", condition: open_neurons, alpha: -8, claimed: 0.71}
      - {cell: "open neurons α=8", condition: open_neurons, alpha: 8, claimed: 0.99}
      - {cell: "open neurons α=16", condition: open_neurons, alpha: 16, claimed: 2.56}
      - {cell: "random pairs α=−8", condition: random_open, alpha: -8, claimed: 0.76}
      - {cell: "random pairs α=8", condition: random_open, alpha: 8, claimed: 0.95}
      - {cell: "random pairs α=16", condition: random_open, alpha: 16, claimed: 1.94}
      - {cell: "vector α=−8", condition: sae_open_close, alpha: -8, claimed: 0.73}
      - {cell: "vector α=8", condition: sae_open_close, alpha: 8, claimed: 0.92}
      - {cell: "vector α=16", condition: sae_open_close, alpha: 16, claimed: 2.80}
      - {cell: "random vectors α=−8", condition: random_vector, alpha: -8, claimed: 0.80}
      - {cell: "random vectors α=8", condition: random_vector, alpha: 8, claimed: 0.67}
      - {cell: "random vectors α=16", condition: random_vector, alpha: 16, claimed: 0.83}

  embedded:
    title: "The embedded policy on its task (quick: init states 0–4 of each instruction)"
    readme: "The embedded default: How well it works"
    sweep: assets/sweeps/embedded_eval.yaml
    inits: 5                                            # 25 rollouts, horizon 400
    cells:
      - {cell: "success, plain instruction", metric: success,
         instruction: "pick up the alphabet soup and place it in the basket", claimed: 0.86}
      - {cell: "speed quickly / slowly", metric: "ratio:mean_disp",
         instruction: "quickly pick up the alphabet soup and place it in the basket",
         over: {instruction: "slowly pick up the alphabet soup and place it in the basket"}, claimed: 2.22}
      - {cell: "max height high − low (m)", metric: "diff:max_height",
         instruction: "pick up the alphabet soup and place it in the basket, lifting it high",
         over: {instruction: "pick up the alphabet soup and place it in the basket, keeping it low"}, claimed: 0.176}

  speed_study:
    title: "Speed study of issue #11 (embedded policy): mean eef displacement per step"
    readme: "Steering"
    sweep: assets/sweeps/embedded_speed_study.yaml
    # All 10 init states: its random controls pair one draw with each init (pair_draws), so it cannot be cut.
    metric: "mean:mean_disp"
    cells:                                              # mean eef displacement, m/step (README study table)
      - {cell: "baseline", claimed: 0.00598}
      - {cell: "prompt_quickly", condition: prompt_quickly, claimed: 0.00774}
      - {cell: "prompt_slowly", condition: prompt_slowly, claimed: 0.00348}
      - {cell: "keyword_fast α=-10", condition: keyword_fast, alpha: -10, claimed: 0.00594}
      - {cell: "keyword_fast α=5", condition: keyword_fast, alpha: 5, claimed: 0.00586}
      - {cell: "keyword_fast α=10", condition: keyword_fast, alpha: 10, claimed: 0.00607}
      - {cell: "attributed_fast α=-10", condition: attributed_fast, alpha: -10, claimed: 0.00366}
      - {cell: "attributed_fast α=5", condition: attributed_fast, alpha: 5, claimed: 0.00214}
      - {cell: "attributed_fast α=10", condition: attributed_fast, alpha: 10, claimed: 0.00178}
      - {cell: "sae_fast_slow α=-8", condition: sae_fast_slow, alpha: -8, claimed: 0.00612}
      - {cell: "sae_fast_slow α=8", condition: sae_fast_slow, alpha: 8, claimed: 0.00644}
      - {cell: "random_vector α=-8", condition: random_vector, alpha: -8, claimed: 0.00618}
      - {cell: "random_vector α=8", condition: random_vector, alpha: 8, claimed: 0.00599}
      - {cell: "random_fast α=-10", condition: random_fast, alpha: -10, claimed: 0.00597}
      - {cell: "random_fast α=5", condition: random_fast, alpha: 5, claimed: 0.00635}
      - {cell: "random_fast α=10", condition: random_fast, alpha: 10, claimed: 0.00585}
      - {cell: "random_attributed α=-10", condition: random_attributed, alpha: -10, claimed: 0.00339}
      - {cell: "random_attributed α=10", condition: random_attributed, alpha: 10, claimed: 0.00278}

  benchmarks:
    title: "Benchmark ratios (benchmarks/, one run each, checked against the README's targets)"
    cells:
      - {cell: "sweep speed-up 2 vs 1 workers", command: "benchmarks/bench_rollout.py",
         pattern: 'speed-up 2 vs 1 workers: ([0-9.]+)x', claimed: 1.82, target: ">= 1.7"}
      - {cell: "no-op hooks / plain chunk", command: "benchmarks/bench_models.py",
         pattern: 'overhead ratio ([0-9.]+)', claimed: 0.97, target: "<= 1.1"}
      - {cell: "SAE-steered / plain chunk", command: "benchmarks/bench_sae.py",
         pattern: 'steered chunk .*ratio ([0-9.]+)', target: "<= 1.1"}
      - {cell: "vocab projection / GEMM", command: "benchmarks/bench_vocab.py",
         pattern: 'ratio projection / GEMM: ([0-9.]+)', claimed: 1.10, target: "<= 1.5"}
      - {cell: "dashboard + browser steps/s", command: "benchmarks/bench_dashboard.py",
         pattern: 'dash\+browser +([0-9.]+) steps/s', claimed: 12.90, target: ">= 10"}
      - {cell: "dashboard + browser / headless steps/s", command: "benchmarks/bench_dashboard.py",
         pattern: 'dash\+browser / headless ([0-9.]+)', claimed: 0.79, target: ">= 0.9"}
      - {cell: "what-if latency (s)", command: "benchmarks/bench_dashboard.py",
         pattern: 'what-if latency .*? median ([0-9.]+) s', claimed: 0.37, target: "<= 1"}
