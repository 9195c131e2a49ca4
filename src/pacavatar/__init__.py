"""pacavatar: a robotic avatar driven from a pressure mattress, with a perceiving-acting-cycle
cognitive platform (growing neural gas, spike response network, Hebbian association)."""

__version__ = "0.1.0"
__all__ = ["__version__"]
