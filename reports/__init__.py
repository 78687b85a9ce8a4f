"""Findings to files: CSV, markdown, JSON. Never recomputes anything."""
