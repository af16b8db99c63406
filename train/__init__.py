"""Training and benchmark entry points."""
