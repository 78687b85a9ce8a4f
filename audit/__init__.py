"""Commonsense Audit: a data-quality auditor for autonomous-driving logs."""

from __future__ import annotations

import os

__version__ = "0.1.0"

# pyarrow (the findings store; pandas imports it too once it is installed) takes its buffers
# from mimalloc or jemalloc by default, whose arenas reserve address space up front: under a
# scheduler's address-space limit (ulimit -v, RLIMIT_AS; tests/hostile.py runs at 2 GB) torch
# then fails to map its library. The store's tables are small: the system allocator serves
# them. Set before anything imports pyarrow; a value the user set is kept.
os.environ.setdefault("ARROW_DEFAULT_MEMORY_POOL", "system")
