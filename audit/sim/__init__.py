"""Traffic simulation (SUMO) that writes driving logs following the log contract."""
