"""pickfsm: robust pick-and-place cell controllers as hierarchical state machines."""

__version__ = "0.1.0"
