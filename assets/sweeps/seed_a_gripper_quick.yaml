# A quick version of seed_a_gripper.yaml (minutes, not hours): the SAE open-vs-close vector at a few
# alphas on 10 init states; alpha 0 is the baseline (bit-identical with the error term kept).
name: seed_a_gripper_quick
model: embedded
horizon: 160
seeds: [0]
tasks:
  - {suite: libero_object, task: 0, inits: 10}
alphas: [-16, -8, 8, 16, 32]
record_poses: false
conditions:
  - {name: baseline}
  - {name: sae_open_close, spec: "sae:L16:v=open_close@1"}
