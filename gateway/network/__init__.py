"""The network contract: typed values, faults, E2E, receive checks and the codec."""
