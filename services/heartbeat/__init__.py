"""A minimal service: a 1 Hz heartbeat, a typed echo rpc and a fire-and-forget command.

It stands in for the real services in the demo and the bus tests, and shows the shape every
service follows: ``setup`` wires the bus, the core is plain functions.
"""
