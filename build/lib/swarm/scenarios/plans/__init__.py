"""Built-in fault plans for `swarm faults --plan NAME`."""
