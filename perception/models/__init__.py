"""PyTorch networks, training targets and losses (training side only)."""

__all__: list[str] = []
