"""Cost of the adaptive fuzzy model (microseconds per call).

On the fuzzy predictor the paper's case 1 controller builds (its approximate model,
``alpha = 0.92``), at inputs from the operating range. What the controller runs (the C
kernels of :mod:`wmr_components.fuzzy.native` where they can be built, as here):

- ``fuzzy_predict_jac_us`` / ``fuzzy_predict_us``: a 5-step prediction (``Np`` of the
  paper) with and without the Jacobian (:meth:`FuzzyPredictor.predict`);
- ``fuzzy_observe_us``: one :meth:`FuzzyPredictor.observe`, both systems adapted;
- ``fuzzy_steady_us``: the reference input's fixed points,
  :meth:`FuzzyPredictor.steady_voltages`;

and the same three on the numpy reference paths (``kernels = "numpy"``), as
``fuzzy_predict_jac_numpy_us``, ``fuzzy_observe_numpy_us``, ``fuzzy_steady_numpy_us``,
with ``fuzzy_ratio_native_vs_numpy`` (their summed cost, C over numpy). The numpy
reference's building blocks:

- ``fuzzy_eval_grad_us``: one fuzzy system alone (45 rules, 3 inputs), output and input
  gradient through :meth:`GaussianFuzzySystem.gradient`;
- ``fuzzy_step_derivatives_us``: one step of the velocity model with its derivatives,
  both systems, through ``FuzzyPredictor._velocities(..., derivatives=True)`` (the fused
  numpy kernel each horizon step of the numpy prediction calls);
- ``fuzzy_adapt_us``: one adaptation step of one system (eqs. (23)-(25),
  :meth:`GaussianFuzzySystem.adapt`).

Each figure is the median over ``repeat`` rounds of the mean over a batch of calls.

Run alone: ``python -m wmr_benchmarks.bench_fuzzy [--repeat N] [--quick]``.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

from .common import figure, main_for, median, time_per_call

# The controller's approximate model in paper case 1.
MODEL = {"m_c": 25.2, "I_c": 10.94, "K1": 8.64, "K2": 2.074}


def predictor(kernels: str = "auto"):
    """The case 1 controller's fuzzy predictor (freshly initialised), on ``kernels``."""
    from wmr_components.predictors import make_predictor
    from wmr_components.robot_model import RobotParameters

    return make_predictor("fuzzy", RobotParameters.from_dict(MODEL), 0.1, alpha=0.92,
                          fuzzy={"kernels": kernels})


def run(repeat: int = 5, quick: bool = False) -> dict[str, Any]:
    """Time the fuzzy model's calls.

    Parameters
    ----------
    repeat : int
        Rounds (figures are medians over them).
    quick : bool
        Smaller batches.

    Returns
    -------
    dict
        ``figures`` (name -> figure in us).
    """
    number = 200 if quick else 2000
    rng = np.random.default_rng(1)
    pred = predictor()
    s1 = pred.systems[0]
    # Normalised inputs of system 1 at typical operating points.
    xs = [tuple(x) for x in rng.uniform(-0.6, 0.6, size=(64, 3))]
    ys = rng.uniform(-0.5, 0.5, size=64).tolist()
    it = iter(range(1 << 62))

    def grad():
        s1.gradient(xs[next(it) & 63])

    def step_deriv():
        k = next(it) & 63
        pred._velocities(1.5 * xs[k][0], 0.2, 6.0, 5.0, True)

    work = s1.copy()

    def adapt():
        k = next(it) & 63
        work.adapt(xs[k], ys[k], 0.92, premise_rate=1.0, max_premise_step=0.02)

    state = np.array([19.0, 24.0, 1.57, 1.4, 0.2])
    u = np.array([6.0, 5.0])
    u_seq = np.tile([6.0, 5.0], (5, 1))

    def controller_calls(p, suffix: str = ""):
        work = copy.deepcopy(p)

        def observe():
            k = next(it) & 63
            state[3] = 1.4 + 0.1 * xs[k][0]
            work.observe(state, u)

        def predict_jac():
            p.predict(state, u_seq)

        def predict():
            p.predict(state, u_seq, jacobian=False)

        def steady():
            k = next(it) & 63
            p.steady_voltages(1.5 + 0.5 * xs[k][0], 0.2 + 0.2 * xs[k][1])

        out = {f"fuzzy_observe{suffix}_us": observe,
               f"fuzzy_predict_jac{suffix}_us": predict_jac,
               f"fuzzy_steady{suffix}_us": steady}
        if not suffix:
            out["fuzzy_predict_us"] = predict
        return out

    calls = {"fuzzy_eval_grad_us": grad, "fuzzy_step_derivatives_us": step_deriv,
             "fuzzy_adapt_us": adapt, **controller_calls(pred),
             **controller_calls(predictor("numpy"), "_numpy")}
    rounds: dict[str, list[float]] = {k: [] for k in calls}
    for _ in range(max(1, repeat)):
        for name, fn in calls.items():
            n = number // 5 if name.startswith(("fuzzy_predict", "fuzzy_steady")) else number
            rounds[name] += time_per_call(fn, n, 1)
    figures = {k: figure(1e6 * median(v), "us") for k, v in rounds.items()}
    parts = ("observe", "predict_jac", "steady")
    native = sum(figures[f"fuzzy_{k}_us"]["value"] for k in parts)
    numpy_ = sum(figures[f"fuzzy_{k}_numpy_us"]["value"] for k in parts)
    figures["fuzzy_ratio_native_vs_numpy"] = figure(native / numpy_, "x")
    notes = [f"the controller's predictor runs on {pred.kernels!r} kernels"]
    return {"figures": figures, "notes": notes}


def main(argv: list[str] | None = None) -> None:
    """Command line of ``python -m wmr_benchmarks.bench_fuzzy``."""
    main_for("bench_fuzzy", run, argv)


if __name__ == "__main__":
    main()
