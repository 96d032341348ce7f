"""Built-in scenario files (installed as swarm.scenarios); `swarm scenarios` lists them."""
