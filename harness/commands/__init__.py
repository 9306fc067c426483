"""Subcommands of the `flyhil` command (see harness/cli.py)."""
