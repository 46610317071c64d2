"""Subcommands of ``pedsafe`` (see app/cli.py)."""
