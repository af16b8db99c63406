"""What every command shares: ``--set`` overrides, provenance and atomic outputs."""
