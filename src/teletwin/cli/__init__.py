"""Command-line interface: `teletwin …` subcommands."""
