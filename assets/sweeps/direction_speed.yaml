# Issue 22 study: does a tool-found residual direction change the embedded policy's speed against matched
# random directions of the same norm, with the task still done, in both directions; and does the target-
# speed controller hold a target where it does not on random directions?
# libero_object task 0 (the embedded policy's task), 10 init states per cell, horizon 400, seed 0.
#
# Before the sweep (once; the direction ships in assets/directions/, this rebuilds it):
#   vlalens direction build --name fast_slow --frames 16          # CAA, "quickly"/"slowly", 16 rollout frames
#   vlalens direction scan fast_slow --positions text --alphas -5 5 --random 10 --frames 4 --layers 0-12 --seed 1
# The scan's best layer at the text positions (2026-12-18, 4 rollout frames of init 0, seed 1, 10 random
# directions): L2, effect 0.47x / 0.51x the prompt's at alpha -5 / +5, z -5.6 / +6.6 against the random
# directions (L1: z -3.4 / +4.9, L7: -3.6 / +7.0; layers 8-12: |z| <= 2.6).
# `ref` is the unsteered speed in mm/step: 6 = the speed study's baseline on these 10 inits (5.98 mm/step,
# assets/claims.yaml speed_study; this sweep's baseline cell is the same rollouts). If this sweep's baseline
# differs by more than 5 %, set ref to it and rerun the eight target_* conditions (their rollout ids change with
# the spec; the other cells are kept).
#
# Cells (rollouts): baseline 10, prompts 20, direction 6 alphas x 10 = 60, its matched random directions
# (10 draws paired with the 10 inits) 60, the same drawn from the residual's covariance (cov=resid: the
# null beside the isotropic one) 60, controller on the direction at 1.3x and 0.7x: 20, the same controller on the
# matched random directions (paired draws): 20; the controller at 1.1x and 0.85x with alpha bounded to +-10,
# on the direction and on its random directions: 40. Total 290 rollouts of <= 400 steps.
# Cost (2026-12-18, AMD EPYC 2-core box, 2 Ray workers, partly loaded by tests): the first 230 rollouts in
# 53 min (86.6 worker-minutes, 22.6 s per rollout: successes stop early). Results: docs/results/directions.md.
# Run:    vlalens sweep assets/sweeps/direction_speed.yaml --out runs/direction_speed
#         (resumable: into the dir of the 230-rollout run it runs only the 60 random_dir_resid rollouts,
#         ~23 worker-minutes, ~12 min on 2 workers)
# Report: vlalens report runs/direction_speed  (per cell speed, Wilson success, d vs baseline and vs the
#         matched control with bootstrap CIs and permutation p); the controller's tracking error per rollout
#         is in the step table (`alpha` column per step) and Rollout.metrics["tracking_error"].
name: direction_speed
model: embedded
horizon: 400
seeds: [0]
tasks:
  - {suite: libero_object, task: 0, inits: 10}
alphas: [-10, -5, -2.5, 2.5, 5, 10]
record_poses: false
conditions:
  - {name: baseline}
  - {name: prompt_quickly, spec: 'prompt:"quickly "'}
  - {name: prompt_slowly, spec: 'prompt:"slowly "'}
  # L2 (the scan's best): the fast-minus-slow direction at the instruction's tokens (all-position edits broke the
  # loop in the issue's pilot); +alpha = the "quickly" side.
  # Two nulls: its matched control (isotropic, the report's "d vs random") and random directions from the
  # residual's own covariance at L2 (the direction file's top 32 principal axes), shown beside it by the report.
  - {name: dir_fast_slow, spec: "dir:L2:v=fast_slow@5[pos=text]", control: [random_dir, random_dir_resid]}
  - {name: random_dir, spec: "random-dir:L2:~fast_slow@5#0[pos=text]", draws: 10, pair_draws: true}
  - {name: random_dir_resid, spec: "random-dir:L2:~fast_slow@5#0[pos=text,cov=resid]", draws: 10, pair_draws: true}
  # The controller: alpha set once per chunk (bounded to +-20, gain 10) from the measured eef speed.
  - {name: target_fast, spec: "target:1.3(dir:L2:v=fast_slow@0[pos=text])[ref=6]", control: target_fast_random}
  - {name: target_slow, spec: "target:0.7(dir:L2:v=fast_slow@0[pos=text])[ref=6]", control: target_slow_random}
  - {name: target_fast_random, spec: "target:1.3(random-dir:L2:~fast_slow@0#0[pos=text])[ref=6]", draws: 10,
     pair_draws: true}
  - {name: target_slow_random, spec: "target:0.7(random-dir:L2:~fast_slow@0#0[pos=text])[ref=6]", draws: 10,
     pair_draws: true}
  # Targets inside the range the fixed alphas reach with the task kept (a first look at 5 inits: alpha -10 ...
  # +5 gave 0.82x ... 1.09x of the baseline, 80-100 % success), with alpha bounded to that range (max=10).
  - {name: target_up, spec: "target:1.1(dir:L2:v=fast_slow@0[pos=text])[ref=6,max=10]", control: target_up_random}
  - {name: target_down, spec: "target:0.85(dir:L2:v=fast_slow@0[pos=text])[ref=6,max=10]", control: target_down_random}
  - {name: target_up_random, spec: "target:1.1(random-dir:L2:~fast_slow@0#0[pos=text])[ref=6,max=10]", draws: 10,
     pair_draws: true}
  - {name: target_down_random, spec: "target:0.85(random-dir:L2:~fast_slow@0#0[pos=text])[ref=6,max=10]", draws: 10,
     pair_draws: true}
