"""The adaptive fuzzy predictor of the paper.

- :mod:`.system` - a Gaussian fuzzy system (the numpy reference);
- :mod:`.rules` - the rule bases of the paper's Tables 1-2, as data;
- :mod:`.kernels` - the multi-step prediction and its Jacobian (numpy);
- :mod:`.native` - the same per-sample work in C (``native.c``);
- :mod:`.predictor` - the predictor the NMPC uses: two systems adapted online.
"""
