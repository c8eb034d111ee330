"""Live view of the juggler graph in Foxglove (a WebSocket bridge on foxglove-sdk)."""
