"""The simulator (installed as swarm.world): geometry, sensing, raycasting, dynamics, the world server, the engine."""
