"""The daemon's socket API: its wire schema and its client (standard library only)."""
