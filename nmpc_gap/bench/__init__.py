"""Speed measurements for BENCHMARKS.md (``nmpc-gap bench {core, mpc, calibration}``).

Not part of the library's import path: nothing in ``nmpc_gap`` imports this package except the
``bench`` command. :mod:`.timing` holds the shared timing helpers.
"""
