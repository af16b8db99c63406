"""masenv."""
