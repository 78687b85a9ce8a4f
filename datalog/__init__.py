"""Reasoning floor: facts in, findings out. The only code that imports pyDatalog."""
