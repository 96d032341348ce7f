"""Built-in sweep files for `swarm sweep NAME` (installed as swarm.scenarios.sweeps)."""
