"""thymio-swarm: simulated Thymio II swarms for learning communication-aware coordination."""

__version__ = "0.1.0"
