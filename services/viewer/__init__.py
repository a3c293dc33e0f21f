"""A live view: a Foxglove WebSocket server that bridges the ``viz/*`` channels from the bus."""
