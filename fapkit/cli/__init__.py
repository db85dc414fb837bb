"""The ``fapkit`` command: ``main.py`` plus one module per subcommand."""
