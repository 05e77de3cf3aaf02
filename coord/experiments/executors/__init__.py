"""Executors: run resolved episodes and hand their records back to the driver."""
