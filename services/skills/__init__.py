"""The skill library: trajectory execution, adaptive pouring, tool changing, device control.

The controllers are pure (``pouring.PourController``); the service shell drives them on sim
time over the bus.
"""
