"""Offline gap calibration (installed as ``nmpc_gap.calibration``)."""
