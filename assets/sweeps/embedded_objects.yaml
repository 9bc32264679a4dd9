# Does the embedded policy see and choose? Every graspable of libero_object task 0's scene named in turn, on
# ten init states no demonstration used (40-49), with the cameras as they are and blank (blank:all: the policy
# reads mid-grey from every camera, the simulator runs on): what it places when it can look, and what it places blind.
# Run: vlalens sweep assets/sweeps/embedded_objects.yaml --out runs/embedded_objects --workers 2
#      vlalens report runs/embedded_objects        (named x placed, Wilson CIs)
name: embedded_objects
model: embedded
horizon: 400
seeds: [0]
tasks:
  - {suite: libero_object, task: 0, inits: [40, 41, 42, 43, 44, 45, 46, 47, 48, 49],
     objects: [alphabet soup, salad dressing, cream cheese, milk, tomato sauce, butter]}
record_poses: false
conditions:
  - {name: baseline}
  - {name: blind, spec: "blank:all"}
