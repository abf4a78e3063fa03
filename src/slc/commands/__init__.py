"""Implementations of the CLI commands (argument parsing lives in ``slc.cli``)."""
