"""Subcommands of the ``neupro-gym`` command, one module each."""
