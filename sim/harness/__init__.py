"""swarm-mission: the multi-process, Docker-free mission harness."""
