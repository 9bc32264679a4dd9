# The embedded policy on its own task (assets/embedded_task.json): success with the plain
# instruction on 50 init states, and whether manner words change speed and carry height.
# Run: .venv/bin/python benchmarks/eval_embedded.py
name: embedded_eval
model: embedded
horizon: 400
seeds: [0]
tasks:
  - {suite: libero_object, task: 0, inits: 50}
  - {suite: libero_object, task: 0, inits: 10, instruction: "quickly pick up the alphabet soup and place it in the basket"}
  - {suite: libero_object, task: 0, inits: 10, instruction: "slowly pick up the alphabet soup and place it in the basket"}
  - {suite: libero_object, task: 0, inits: 10, instruction: "pick up the alphabet soup and place it in the basket, lifting it high"}
  - {suite: libero_object, task: 0, inits: 10, instruction: "pick up the alphabet soup and place it in the basket, keeping it low"}
record_poses: false
conditions:
  - {name: baseline}
