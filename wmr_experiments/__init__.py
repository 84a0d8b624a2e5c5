"""Experiments built on the engine: the paper's report, studies, exports and cross-checks.

This package uses the engine (:mod:`wmr_cosim`) as a library (scenarios in, results out) and adds
its commands to ``wmr-cosim`` through the ``wmr_cosim.commands`` entry points; the engine
never imports it. ``wmr_experiments.scenarios`` is the repository's ``scenarios/`` folder,
installed as package data.
"""
