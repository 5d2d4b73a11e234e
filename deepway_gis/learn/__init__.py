"""Training and measurement, never imported by the runtime (import contract in pyproject.toml):
synthetic fields, datasets, waypoint placement conventions, AP and CS metrics, ``deepway
evaluate``, the PyTorch network and its training."""
