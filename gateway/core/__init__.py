"""The decision core: pure, deterministic (time is an argument; no I/O)."""
