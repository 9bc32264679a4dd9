# The baseline cells of the objects sweep's quick half (embedded_objects_quick.yaml: init states 40-44, every
# graspable of task 0's scene named; 30 rollouts) with the residuals of eight VLM layers recorded at every chunk
# start, and the chunk's spread over 4 noise draws (the failure meter's spread baseline), for `vlalens probe
# fit|failure`. No blanked camera: its failures any meter would see. Its rollouts have
# the objects sweep's ids: `vlalens report` reads the same dir (named x placed).
# Run: vlalens probe collect assets/sweeps/probes_quick.yaml --out runs/probes --workers 2
name: probes_quick
model: embedded
horizon: 400
seeds: [0]
tasks:
  - {suite: libero_object, task: 0, inits: [40, 41, 42, 43, 44],
     objects: [alphabet soup, salad dressing, cream cheese, milk, tomato sauce, butter]}
record_poses: false
features: {layers: [0, 4, 8, 12, 16, 20, 24, 28], spread: 4}
conditions:
  - {name: baseline}
