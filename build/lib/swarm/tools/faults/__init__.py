"""Fault injection: plans, a frame-level TCP fault proxy, namespace hosts, `swarm faults` and its report."""
