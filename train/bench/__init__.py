"""``masenv bench``: the table, its error decomposition and the backlash evaluation."""
