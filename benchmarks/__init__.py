"""
The benchmark studies of sb3-frpo, one module each, their runs declared as data (``paper_table.EXPERIMENTS``,
``learning.EXPERIMENTS``, ``_suite.SUITES``, ``stability.VARIANTS``, ``offline_protocol.EXPERIMENTS``,
``offline.EXPERIMENTS``, ``her.COMMITTED``, ``behaviour.COMMITTED``) and gathered by name in :mod:`benchmarks.registry`;
run from the repository's root by ``python -m benchmarks run NAME`` (:mod:`benchmarks.__main__`, on Ray:
:mod:`benchmarks.engine`). What they share: :mod:`benchmarks.runner`, whose specs are every run (``RunSpec``,
``HerRunSpec``, ``BehaviourRunSpec``, ``OfflineRunSpec``, ``ComparisonRunSpec``: resumable runs, the run ids, the
claims, the rows), and :mod:`benchmarks._common` (the one row writer, the commit stamp). The tools (``throughput``,
``speed``, ``memory``, ``replay_identity``, ``summaries``, ``offline_datasets``, ...) are ``python -m
benchmarks.<tool>``.
"""
