"""Making policies, not reading them: scripted demonstrations recorded as LeRobot datasets (demos.py) and
the embedded SmolVLA-135's action-expert training (embedded.py). core/models/ holds the adapters only."""
