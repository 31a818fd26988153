"""Reproduction of the paper's tables and figures on the twin: one module per table or figure,
each with ``run(config) -> dict``, and sweeps on dask.distributed (:mod:`.sweep`).

==================  ==========================================================
module              reproduces
==================  ==========================================================
``table1``          Table I and Fig. 7 (model comparison)
``table2``          Table II (mean RMSE over M x P, unstable cells marked)
``table3``          Table III (overshoot and rise time for lambda)
``fig8``            Fig. 8 (update laws under mismatch)
``table4``          Table IV and Figs. 9-11 (every controller, three references)
``fig12``           Fig. 12 (one revolution at 12 N, 1 mm/s)
``fig13``           Fig. 13 (pressure-film maps, inner/outer difference)
``table5``          Table V (line width from a pressure-to-width model)
``table6_7``        Tables VI-VII (computation time, routine shares)
``monte_carlo``     beyond the paper: plant variants, web-speed limit
==================  ==========================================================

:func:`flexmpc.experiments.reproduce.run_reproduction` runs them all.
"""

from flexmpc.experiments.config import ReproduceConfig, full_config, quick_config

__all__ = ["ReproduceConfig", "full_config", "quick_config"]
