"""microbot: hierarchical planning for microrobots in blood vessels (Yang, Bevan & Li 2022)."""

__version__ = "0.1.0"
