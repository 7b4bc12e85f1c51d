"""The ``mecanum-drive`` command line: the shell (:mod:`.shell`) and one module per subcommand."""
