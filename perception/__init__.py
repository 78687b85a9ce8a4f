"""Offline perception: arrays in, predictions out. The only code that imports torch."""
