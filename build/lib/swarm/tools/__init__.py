"""Operator tooling (installed as swarm.tools): running, recording, faults, studies, deployment."""
