"""Workflow stages as functions of file paths.

Each function reads its inputs, calls the library and writes its outputs atomically, so the
Snakemake scripts in ``workflow/scripts/`` stay a few lines long and tests can call the same code.
"""
