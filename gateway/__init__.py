"""crane-gateway: a CAN-bus stability gateway for truck-mounted loader cranes."""

__version__ = "0.1.0"
