"""The thin shell that runs the drive: its wiring, the fixed-rate loop, its health, real-time
settings, and the same drive run over a recording (replay)."""
