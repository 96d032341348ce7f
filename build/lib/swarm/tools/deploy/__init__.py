"""Real hosts: `swarm deploy keys`, per-process credentials and the router's access control."""
