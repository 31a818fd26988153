"""The paper's published values (``flexmpc/data/paper_values.json``): :mod:`flexmpc._paper`,
under the name the experiments import."""

from __future__ import annotations

from flexmpc._paper import PaperValues, paper_values

__all__ = ["PaperValues", "paper_values"]
