"""The ``smric`` command line: one module per command, loaded lazily by :mod:`smric_cli.cli.main`."""
