"""A live lab session: the closed loop as a service for a tracker and a coil driver, with a dashboard (docs/lab.md)."""
