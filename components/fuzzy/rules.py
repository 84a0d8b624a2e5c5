"""The rule bases of the two fuzzy systems (Tables 1 and 2 of Sinaeefar & Farrokhi)
and the membership functions of their sets.

Each fuzzy system has three inputs ``[own velocity, other velocity, voltage input]``:

- system 1: ``[v(k-1), omega(k-1), u_r(k-1) + u_l(k-1)]`` -> ``v(k)`` (Table 1),
- system 2: ``[omega(k-1), v(k-1), u_r(k-1) - u_l(k-1)]`` -> ``omega(k)`` (Table 2).

A table is written as three sub-tables (A), (B), (C) for the voltage input N, Z, P; each
sub-table has one row per set of the own velocity (N, Z, P) and one column per set of the
other velocity (NB, NS, Z, PS, PB). The entry names the output set (NB .. PB).

The rules are numbered ``l = 15 * voltage + 5 * own + other`` (sub-table major), which is
the order of :func:`rule_indices` and of the consequents in
:mod:`wmr_components.fuzzy.predictor`.

Membership functions
--------------------
Fig. 3 (the membership functions) is missing from the text; the choice here, in the
predictor's normalised units (inputs within about ``[-1, 1]``): own velocity N/Z/P at
-1, 0, 1 (width 0.5); other velocity NB..PB at -1, -0.5, 0, 0.5, 1 (width 0.25);
voltage input N/Z/P at -1, 0, 1 (width 0.5); output sets NB..PB at -1, -2/3, ..., 1
(:data:`OUTPUT_CENTRES`, only used to initialise from the tables). Each input's sets
are evenly spread over the range with neighbouring centres two widths apart, so
neighbours cross at ``exp(-1/2)`` (about 0.6) of their peak and no input in range falls
between rules.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "OWN_SETS",
    "OTHER_SETS",
    "VOLTAGE_SETS",
    "OUTPUT_SETS",
    "TABLE_1",
    "TABLE_2",
    "rule_indices",
    "consequent_indices",
    "OUTPUT_CENTRES",
    "paper_layout",
]

OWN_SETS = ("N", "Z", "P")
OTHER_SETS = ("NB", "NS", "Z", "PS", "PB")
VOLTAGE_SETS = ("N", "Z", "P")
OUTPUT_SETS = ("NB", "NM", "NS", "Z", "PS", "PM", "PB")

# Table 1: rows v(k) in N, Z, P; columns omega(k) in NB..PB; sub-tables u_r + u_l in N, Z, P.
TABLE_1 = (
    (  # (A) u_r + u_l is N
        ("NB", "NM", "NS", "Z", "PM"),
        ("NB", "NM", "Z", "Z", "PS"),
        ("NB", "NM", "NM", "NB", "Z"),
    ),
    (  # (B) u_r + u_l is Z
        ("NM", "NM", "Z", "NM", "PM"),
        ("NM", "Z", "Z", "PS", "PS"),
        ("NB", "NM", "NM", "NM", "PS"),
    ),
    (  # (C) u_r + u_l is P
        ("NS", "PS", "PS", "PM", "PB"),
        ("NS", "Z", "Z", "PS", "PM"),
        ("NB", "NM", "NM", "NM", "PM"),
    ),
)

# Table 2: rows omega(k) in N, Z, P; columns v(k) in NB..PB; sub-tables u_r - u_l in N, Z, P.
TABLE_2 = (
    (  # (A) u_r - u_l is N
        ("NB", "NB", "NS", "NS", "Z"),
        ("NB", "NS", "Z", "NM", "Z"),
        ("NB", "NM", "Z", "PM", "PM"),
    ),
    (  # (B) u_r - u_l is Z
        ("NB", "NB", "Z", "Z", "Z"),
        ("NM", "Z", "Z", "Z", "PM"),
        ("NB", "NM", "PS", "PB", "PB"),
    ),
    (  # (C) u_r - u_l is P
        ("NM", "NM", "PS", "PS", "PM"),
        ("NM", "PS", "PS", "PS", "PM"),
        ("NB", "NM", "PS", "PB", "PB"),
    ),
)


def rule_indices() -> np.ndarray:
    """Membership-function indices of every rule.

    Returns
    -------
    ndarray of int, shape (45, 3)
        Row ``l`` holds ``[own, other, voltage]`` set indices of rule ``l`` (own in 0..2,
        other in 0..4, voltage in 0..2), in the order ``l = 15 * voltage + 5 * own + other``.
    """
    idx = [
        (own, other, volt)
        for volt in range(len(VOLTAGE_SETS))
        for own in range(len(OWN_SETS))
        for other in range(len(OTHER_SETS))
    ]
    return np.array(idx, dtype=int)


def consequent_indices(table) -> np.ndarray:
    """Output-set index (0 = NB .. 6 = PB) of every rule of ``table``.

    Parameters
    ----------
    table : TABLE_1 or TABLE_2 (nested tuples of set names, shape 3 x 3 x 5)

    Returns
    -------
    ndarray of int, shape (45,)
    """
    return np.array(
        [OUTPUT_SETS.index(name) for sub in table for row in sub for name in row], dtype=int
    )


# Centres of the own-velocity, other-velocity and voltage-input sets and the width of
# each input's sets (normalised units; module docstring).
_OWN_CENTRES = np.array([-1.0, 0.0, 1.0])
_OTHER_CENTRES = np.array([-1.0, -0.5, 0.0, 0.5, 1.0])
_VOLTAGE_CENTRES = np.array([-1.0, 0.0, 1.0])
_WIDTHS = np.array([0.5, 0.25, 0.5])
#: Centres of the output sets NB .. PB (normalised), shape (7,).
OUTPUT_CENTRES = np.linspace(-1.0, 1.0, len(OUTPUT_SETS))


def paper_layout(width_factors=(1.0, 1.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:
    """Centres and widths of the 45 rules in normalised units (see the module docstring).

    Parameters
    ----------
    width_factors : sequence of 3 floats
        Factors (dimensionless) on the default widths of the own-velocity,
        other-velocity and voltage inputs.

    Returns
    -------
    xbar, sigma : ndarray, shape (45, 3)
        Rows in the order of :func:`rule_indices`; columns ``[own, other, voltage]``.
    """
    idx = rule_indices()
    xbar = np.column_stack([_OWN_CENTRES[idx[:, 0]], _OTHER_CENTRES[idx[:, 1]],
                            _VOLTAGE_CENTRES[idx[:, 2]]])
    sigma = np.broadcast_to(_WIDTHS * np.asarray(width_factors, float), xbar.shape).copy()
    return xbar, sigma
