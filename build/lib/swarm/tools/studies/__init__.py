"""Studies over the engine and the runtime: `swarm experiment` (the paper's Sec. VI) and `swarm bench`."""
