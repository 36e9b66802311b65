"""Stand-ins for real hardware that speak the real protocols (loopback sockets, ur_rtde's API)."""
