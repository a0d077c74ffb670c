"""swarm-search: decentralised multi-robot signal-source search over Zenoh."""

__version__ = "0.1.0"
