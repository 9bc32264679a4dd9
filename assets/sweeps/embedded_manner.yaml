# Does a policy that names objects still read its manner words? Every graspable of task 0's scene, named
# plainly and with each manner phrase, on ten init states no demonstration used (40-49): 300 rollouts.
# Run: .venv/bin/python benchmarks/eval_embedded.py --sweep assets/sweeps/embedded_manner.yaml --out runs/embedded_manner
name: embedded_manner
model: embedded
horizon: 400
seeds: [0]
tasks:
  - {suite: libero_object, task: 0, inits: [40, 41, 42, 43, 44, 45, 46, 47, 48, 49],
     objects: [alphabet soup, salad dressing, cream cheese, milk, tomato sauce, butter]}
record_poses: false
conditions:
  - {name: baseline}
  - {name: quickly, instruction: "quickly pick up the {object} and place it in the basket"}
  - {name: slowly, instruction: "slowly pick up the {object} and place it in the basket"}
  - {name: high, instruction: "pick up the {object} and place it in the basket, lifting it high"}
  - {name: low, instruction: "pick up the {object} and place it in the basket, keeping it low"}
