"""Running a swarm: `swarm sim` (in-process), `swarm up` (every process on this machine), `swarm router`."""
