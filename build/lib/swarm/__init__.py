"""Flocking without telling robots from obstacles (Sakai, Fukushima and Matsuno, IEEE TCST 2017).

The top-level modules are what runs on a robot (the laws, perception, the
wire contract, the robot and leader processes); swarm.world is the
simulator and swarm.tools the operator tooling.
"""
