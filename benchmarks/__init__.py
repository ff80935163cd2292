"""
The benchmark studies of sb3-frpo, one module each, run from the repository's root as ``python -m benchmarks.<study>``
(``python -m benchmarks.paper_table --help``). What they share: :mod:`benchmarks.runner` (resumable runs, the run
ids, the claims) and :mod:`benchmarks._common` (the one row writer, the commit stamp).
"""
