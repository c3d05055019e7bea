"""Robots for closed-loop deployment: the interface, drivers, safety limits and the loop."""
