"""Gymnasium environments of nmpc-gap (installed as ``nmpc_gap.envs``)."""
