"""The shipped scenarios: installed as the package ``wmr_experiments.scenarios`` so that
``wmr-cosim run paper_case1`` and ``wmr-cosim report`` find them from any folder."""
