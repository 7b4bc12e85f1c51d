"""The thin shell that runs the drive: the fixed-rate loop, its health, real-time settings."""
