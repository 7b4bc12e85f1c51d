"""The hardware port and what sits on it: the port Protocol, the receive path, the CAN port,
recording, and the port over a recording (replay)."""
