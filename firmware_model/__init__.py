"""Executable models of everything else on the crane's bus (README, "Layout").

The crane's motion and true statics (``crane``), the encoder and load-cell nodes
(``sensors``), the operator's remote (``remote``), the hydraulic valve controller
(``valves``), the scenario's fault injection (``faults``), a CAN bus in virtual time
(``bus``) and the loop that runs them, with or without the gateway core (``sim``).
docs/bench.md describes the models and their defaults.
"""

from firmware_model.sim import SimConfig, SimResult, simulate

__all__ = ["SimConfig", "SimResult", "simulate"]
