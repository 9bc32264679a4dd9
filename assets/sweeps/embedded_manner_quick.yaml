# The quick half of embedded_manner.yaml: init states 40-41 only (60 rollouts, the full file's own ids).
# Run: .venv/bin/python benchmarks/eval_embedded.py --sweep assets/sweeps/embedded_manner_quick.yaml --out runs/embedded_manner
name: embedded_manner_quick
model: embedded
horizon: 400
seeds: [0]
tasks:
  - {suite: libero_object, task: 0, inits: [40, 41],
     objects: [alphabet soup, salad dressing, cream cheese, milk, tomato sauce, butter]}
record_poses: false
conditions:
  - {name: baseline}
  - {name: quickly, instruction: "quickly pick up the {object} and place it in the basket"}
  - {name: slowly, instruction: "slowly pick up the {object} and place it in the basket"}
  - {name: high, instruction: "pick up the {object} and place it in the basket, lifting it high"}
  - {name: low, instruction: "pick up the {object} and place it in the basket, keeping it low"}
