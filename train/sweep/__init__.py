"""``masenv sweep``: a grid of benchmark runs as one pool of tasks (local or Ray)."""
