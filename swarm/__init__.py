"""A Zenoh-distributed, multi-process UAV swarm runtime."""

__version__ = "0.1.0"
