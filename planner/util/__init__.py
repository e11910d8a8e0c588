"""The bottom layer: small helpers every other layer may use (atomic files, NaN-free JSON)."""
