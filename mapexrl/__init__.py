"""mapexrl: a runnable reproduction of MapExRL (indoor exploration with predicted maps and SAC)."""
__version__ = "0.1.0"
