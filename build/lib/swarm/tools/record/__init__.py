"""Recordings: the MCAP file layout, `swarm record`, `swarm replay`, `swarm analyze`, `swarm export`."""
