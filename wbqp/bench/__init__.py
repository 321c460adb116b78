"""Benchmarks of the hierarchy solvers on random and real control problems (``wbqp bench``).

Nothing here is imported by ``import wbqp``: the harness loads only from the ``bench``
subcommand of the CLI or from ``benchmarks/``.

* :mod:`.config`: what a run measures (:data:`~.config.QUICK`, :data:`~.config.FULL`, ...).
* :mod:`.sets`: the test sets (random hierarchies, levels captured from a scenario).
* :mod:`.reference`: DAQP's native hierarchical mode with explicit residual variables.
* :mod:`.weighted`: the weighted single QP (priorities faked by weights).
* :mod:`.solvers`: every compared solver behind one interface.
* :mod:`.metrics`: optimality gaps, time statistics.
* :mod:`.closed_loop`: closed-loop runs of the scenario and the stage-1 tick split.
* :mod:`.scenario_set`: the set of a 3-D scenario (captured levels, both solvers' tick).
* :mod:`.report`: ``REPORT.md`` and ``results.json``.
* :mod:`.run`: the driver (:func:`~.run.run_benchmark`).
"""
