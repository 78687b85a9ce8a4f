"""Recovery of logs whose recording was cut off: a ROS1 bag without its index, an MCAP file
without its footer, a rosbag2 SQLite file without its last pages.

A recorder that crashes or loses power leaves the file's end unwritten: ROS1 `rosbag record`
writes the index (connection and chunk records after the last chunk) only when it closes, and
an MCAP writer its summary and footer. rosbags refuses both files ("Bag index looks damaged",
"File end magic is invalid"), so the whole drive would be lost for want of its last seconds.
Both formats can be read from the front instead: a ROS1 bag's chunks carry the connection
records of the connections first seen in them, and an MCAP file's records come in order. This
module scans them that way, keeps every record before the cut, and hands the messages out like
any other container; the log's warnings say how much was read and that the tail is missing.
A `.db3` file cut short (a copy that stopped, a full disk) is read from its whole pages (`db3.py`
says how).

Messages stay in the file (memory-mapped): the scan keeps where each one is, and reading a
topic decompresses its chunks again, two at a time at most.
This package (one module per format, `chunks.py` shared), `formats.py`, `read.py` and
`fastobjects.py` are the only readers of log files.
"""

from __future__ import annotations

from audit.ingest.recover.chunks import RecoveredContainer
from audit.ingest.recover.db3 import recover_db3, sqlite_pages_missing
from audit.ingest.recover.mcap import recover_mcap
from audit.ingest.recover.ros1 import recover_ros1

__all__ = [
    "RecoveredContainer",
    "recover_db3",
    "recover_mcap",
    "recover_ros1",
    "sqlite_pages_missing",
]
