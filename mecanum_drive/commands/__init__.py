"""Subcommands of the ``mecanum-drive`` command line (one module each)."""
