"""``masenv train``: learners on the batched core (SB3 and RLlib engines, helpers)."""
