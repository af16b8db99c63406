"""``masenv speed``: throughput and memory next to peer simulators and trainers."""
