"""Making policies, not reading them: scripted demonstrations recorded as LeRobot datasets (demos.py) and
the embedded SmolVLA-135's action-expert training (embedded.py). core/models/ holds the adapters only."""


def train_only(module, params) -> None:
    """Gradients for `params` alone (every other parameter of `module` frozen), `module` in training mode."""
    for p in module.parameters():
        p.requires_grad_(False)
    for p in params:
        p.requires_grad_(True)
    module.train()
