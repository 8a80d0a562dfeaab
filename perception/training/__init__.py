"""Training loop, augmentation, checkpoints, curves (PyTorch; not needed on board)."""

__all__: list[str] = []
