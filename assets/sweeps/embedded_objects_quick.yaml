# The quick half of embedded_objects.yaml: init states 40-44 only (60 rollouts). Its rollouts are the full
# file's own (same ids), so running the full file into the same --out afterwards runs only the other half.
# Run: vlalens sweep assets/sweeps/embedded_objects_quick.yaml --out runs/embedded_objects --workers 2
name: embedded_objects_quick
model: embedded
horizon: 400
seeds: [0]
tasks:
  - {suite: libero_object, task: 0, inits: [40, 41, 42, 43, 44],
     objects: [alphabet soup, salad dressing, cream cheese, milk, tomato sauce, butter]}
record_poses: false
conditions:
  - {name: baseline}
  - {name: blind, spec: "blank:all"}
