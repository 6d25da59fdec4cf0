"""Subcommands of the ``porosurrogate`` command line (see ``porosurrogate.cli``)."""
