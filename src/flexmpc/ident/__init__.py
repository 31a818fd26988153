"""Identification: excitation, datasets and scaling, the NARX network, Levenberg-Marquardt and
the comparison models."""

from flexmpc.ident.excitation import PAPER_RANGES_V, pulse_train

__all__ = ["pulse_train", "PAPER_RANGES_V"]
