"""``masenv report``: every generated README table, re-made by one command, checked."""
