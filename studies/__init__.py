"""Studies: scripts that reproduce the paper and measure speed and accuracy.

Run one from the repository root as ``python -m studies.NAME`` (it writes to an out folder).
"""
