"""The hardware port and what sits on it: the port Protocol, the CAN port, recording and replay."""
