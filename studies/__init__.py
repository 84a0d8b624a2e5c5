"""The shipped parameter studies: installed as the package ``wmr_experiments.studies`` so
that ``wmr-cosim sweep robustness_case1`` finds them from any folder."""
