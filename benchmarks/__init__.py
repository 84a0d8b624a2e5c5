"""Performance measurements of wmr-cosim against the peers a user could pick instead.

The repository's ``benchmarks/`` folder is installed as the package ``wmr_benchmarks``.
Run all of them with ``wmr-cosim bench [--out DIR]``
(:func:`wmr_benchmarks.run.run_benchmarks`) or one with
``python -m wmr_benchmarks.bench_case1`` (``bench_master``, ``bench_qp``,
``bench_fuzzy``). Figures are medians of several repetitions, and peers are measured
interleaved in the same process run and reported as ratios, because the machines this
runs on are shared and noisy: a ratio taken in one run survives a slow machine, an
absolute figure does not. Targets are checked in the report, never by timed tests.
"""
