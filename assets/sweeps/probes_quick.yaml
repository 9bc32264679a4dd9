# The objects sweep's quick half (embedded_objects_quick.yaml: init states 40-44, every graspable of task 0's
# scene named, plain and blind) with the residuals of eight VLM layers recorded at every chunk start, for
# `vlalens probe fit|failure`. Its rollouts have the objects sweep's ids: `vlalens report` reads the same dir.
# Run: vlalens probe collect assets/sweeps/probes_quick.yaml --out runs/probes --workers 2
name: probes_quick
model: embedded
horizon: 400
seeds: [0]
tasks:
  - {suite: libero_object, task: 0, inits: [40, 41, 42, 43, 44],
     objects: [alphabet soup, salad dressing, cream cheese, milk, tomato sauce, butter]}
record_poses: false
features: {layers: [0, 4, 8, 12, 16, 20, 24, 28]}
conditions:
  - {name: baseline}
  - {name: blind, spec: "blank:image"}
