"""Round-trip swarm with cameras (thesis chapter 5) on a numba engine of our own."""
