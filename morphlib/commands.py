"""Subcommands of the ``morphlib`` command line beyond ``validate`` and ``info``."""


def add_subcommands(sub):
    """Register further subcommands on the argparse sub-parser collection ``sub``."""
    return sub
