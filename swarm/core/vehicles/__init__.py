"""Built-in vehicle presets (swarm/core/airframe.py reads them)."""
