"""Vectorised signal layer: tables from ingest in, per-frame Datalog signal facts out."""
