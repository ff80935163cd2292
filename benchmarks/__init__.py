"""
The benchmark studies of sb3-frpo, one module each, run from the repository's root as ``python -m benchmarks.<study>``
(``python -m benchmarks.paper_table --help``). What they share: :mod:`benchmarks.runner`, whose specs are every
learning run of ``paper_table``, ``suite``, ``stability``, ``offline_protocol``, ``learning`` and ``her`` (``RunSpec``,
``HerRunSpec``, ``OfflineRunSpec``: resumable runs, the run ids, the claims, the rows), and :mod:`benchmarks._common`
(the one row writer, the commit stamp). A study's runs are declared as data: ``paper_table.EXPERIMENTS`` (by name,
``--experiment``), ``_suite.SUITES``, ``stability.VARIANTS``, ``offline_protocol.VARIANTS``. Two tools keep loops of
their own: ``behaviour`` (the offline datasets' behaviour agent, whose checkpoints are kept as the datasets' policies)
and ``offline`` (the quick offline comparisons against d3rlpy).
"""
