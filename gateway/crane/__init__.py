"""The crane model: parameters and statics (no network, no time)."""
