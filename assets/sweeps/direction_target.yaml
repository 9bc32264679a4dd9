# Issue 29 item 6: the target: controller with the twin reference (no ref=): each chunk is compared with its
# unsteered twin (the same observation and start noise, the steer off), so a grasp the policy slows down for
# is no "too slow" error, and the gain comes from the slope measured chunk by chunk. Does it hold a target
# chunk by chunk (tracking error = mean |executed / twin translation ÷ ratio − 1| over the chunks after the
# first) with the task kept, where the same controller on matched random directions does not?
# libero_object task 0 (the embedded policy's task), init states 0-9, horizon 400, seed 0; the direction and
# layer of assets/sweeps/direction_speed.yaml (fast_slow at L2's text tokens, +alpha = the "quickly" side).
# The start alpha is the feed-forward, read off the fixed-alpha cells of direction_speed (alpha -10 ... +5
# gave 0.80x ... 1.07x of the baseline's speed with the task kept): -5 for the slower targets, +5 for the
# faster ones; the controller trims it from there. 0.85x and 1.15x with |alpha| <= 10 lie inside or at the
# edge of what fixed alphas reach; 0.7x and 1.3x with |alpha| <= 20 test the out-of-reach flag.
# Cells: baseline 10; four targets on the direction, 40; the same on paired random directions of the same
# norm (10 draws paired with the 10 inits), 40. 90 rollouts of <= 400 steps; each target: rollout runs the
# model twice per chunk (the twin).
# Run:    vlalens sweep assets/sweeps/direction_target.yaml --out runs/direction_target --workers 2
# Report: vlalens report runs/direction_target   (per cell: speed, success, d vs baseline and vs the matched
#         random control; the target column gives the chunk tracking error, mean alpha, out of reach in k/n)
name: direction_target
model: embedded
horizon: 400
seeds: [0]
tasks:
  - {suite: libero_object, task: 0, inits: 10}
record_poses: false
conditions:
  - {name: baseline}
  - {name: twin_down, spec: "target:0.85(dir:L2:v=fast_slow@-5[pos=text])[max=10]", control: twin_down_random}
  - {name: twin_up, spec: "target:1.15(dir:L2:v=fast_slow@5[pos=text])[max=10]", control: twin_up_random}
  - {name: twin_slow, spec: "target:0.7(dir:L2:v=fast_slow@-5[pos=text])", control: twin_slow_random}
  - {name: twin_fast, spec: "target:1.3(dir:L2:v=fast_slow@5[pos=text])", control: twin_fast_random}
  - {name: twin_down_random, spec: "target:0.85(random-dir:L2:~fast_slow@-5#0[pos=text])[max=10]", draws: 10,
     pair_draws: true}
  - {name: twin_up_random, spec: "target:1.15(random-dir:L2:~fast_slow@5#0[pos=text])[max=10]", draws: 10,
     pair_draws: true}
  - {name: twin_slow_random, spec: "target:0.7(random-dir:L2:~fast_slow@-5#0[pos=text])", draws: 10,
     pair_draws: true}
  - {name: twin_fast_random, spec: "target:1.3(random-dir:L2:~fast_slow@5#0[pos=text])", draws: 10,
     pair_draws: true}
