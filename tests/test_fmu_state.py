"""FMU state get/set/serialize, variable communication steps and independent instances."""

from __future__ import annotations

import numpy as np
import pytest

H = 0.02
PARAMS = dict(F_v_lin=0.5, F_c_lin=1.5, F_v_ang=0.2, F_c_ang=0.5, eps_sgn=0.01)


def inputs(k: int) -> dict:
    """A deterministic, varying input sequence (V, N, N m) for step k."""
    return dict(u_r=6 * np.sin(0.07 * k) + 2, u_l=5 * np.cos(0.05 * k), tau_d_v=0.3 * (k % 7),
                tau_d_w=-0.1 * (k % 3))


def replay(d, k0: int, n: int) -> list[tuple]:
    out = []
    for k in range(k0, k0 + n):
        d.set(inputs(k))
        d.step(H)
        out.append(tuple(d.get().values()))
    return out


@pytest.mark.parametrize("la", [0.0, 0.02])
def test_get_set_state_replay_is_bit_identical(wmr_driver, la):
    d = wmr_driver({**PARAMS, "L_a": la, "h_max": 5e-4})
    replay(d, 0, 25)
    t_saved = d.t
    state = d.fmu.getFMUstate()
    first = replay(d, 25, 30)
    d.fmu.setFMUstate(state)
    d.t = t_saved
    second = replay(d, 25, 30)
    assert first == second  # exact equality of floats: bit-identical
    # A state can be restored more than once, also after more steps.
    d.fmu.setFMUstate(state)
    d.t = t_saved
    assert replay(d, 25, 30) == first
    d.fmu.freeFMUstate(state)


def test_serialize_deserialize_round_trip(wmr_driver):
    d = wmr_driver({**PARAMS, "L_a": 0.01, "h_max": 2e-4})
    replay(d, 0, 10)
    t_saved = d.t
    blob = d.fmu.serializeFMUstate(s := d.fmu.getFMUstate())
    d.fmu.freeFMUstate(s)
    assert isinstance(blob, bytes) and len(blob) > 0
    first = replay(d, 10, 20)
    restored = d.fmu.deSerializeFMUstate(blob)
    d.fmu.setFMUstate(restored)
    d.t = t_saved
    assert replay(d, 10, 20) == first
    # Serializing the restored state gives the same bytes back.
    assert d.fmu.serializeFMUstate(restored) == blob
    d.fmu.freeFMUstate(restored)


def test_serialized_state_moves_to_another_instance(wmr_driver):
    a = wmr_driver({**PARAMS, "m_c": 40.0}, name="a")
    replay(a, 0, 15)
    s = a.fmu.getFMUstate()
    blob = a.fmu.serializeFMUstate(s)
    a.fmu.freeFMUstate(s)
    t_saved = a.t
    expected = replay(a, 15, 10)

    b = wmr_driver(name="b")  # default parameters: the state carries a's parameters
    sb = b.fmu.deSerializeFMUstate(blob)
    b.fmu.setFMUstate(sb)
    b.fmu.freeFMUstate(sb)
    b.t = t_saved
    assert replay(b, 15, 10) == expected
    assert b.get(["m_c"])["m_c"] == 40.0


def test_corrupt_serialized_state_is_refused(wmr_driver):
    from fmpy.fmi1 import FMICallException

    d = wmr_driver()
    s = d.fmu.getFMUstate()
    blob = bytearray(d.fmu.serializeFMUstate(s))
    d.fmu.freeFMUstate(s)
    with pytest.raises(FMICallException) as exc:
        d.fmu.deSerializeFMUstate(bytes(blob[:-1]))
    assert exc.value.status == 3
    d.fmu.reset()


def test_rollback_after_error_via_set_state(wmr_driver):
    from fmpy.fmi1 import FMICallException

    d = wmr_driver()
    d.set(dict(u_r=4.0, u_l=3.0))
    d.step(H)
    s = d.fmu.getFMUstate()
    before = d.get()
    with pytest.raises(FMICallException):
        d.fmu.doStep(d.t + 1.0, H)  # wrong communication point: error state
    with pytest.raises(FMICallException):
        d.fmu.doStep(d.t, H)  # refused in the error state too
    d.fmu.setFMUstate(s)  # the standard's way out of the error state
    d.fmu.freeFMUstate(s)
    assert d.get() == before
    d.step(H)


def test_variable_step_sizes_agree_with_fixed_steps(wmr_driver):
    """One step of 0.1 s equals five of 0.02 s (same RK4 substeps of h_max = 1 ms), and a
    ragged sequence of steps lands close to both."""
    a, b, c = wmr_driver(PARAMS, "a"), wmr_driver(PARAMS, "b"), wmr_driver(PARAMS, "c")
    for d in (a, b, c):
        d.set(dict(u_r=5.0, u_l=3.0, tau_d_v=1.0))
    for _ in range(10):
        a.step(0.1)
        for _ in range(5):
            b.step(0.02)
    for h in [0.013, 0.037, 0.0005, 0.2, 0.05, 0.3, 0.0995, 0.25, 0.0001, 0.0499]:
        c.step(h)
    assert c.t == pytest.approx(1.0, abs=1e-12)
    ya, yb, yc = (np.array(list(d.get().values())) for d in (a, b, c))
    np.testing.assert_allclose(ya, yb, rtol=0, atol=1e-12)
    # Different substeps: equal up to the RK4 truncation error.
    np.testing.assert_allclose(yc, ya, rtol=0, atol=1e-8)
    assert abs(ya[3]) > 0.1  # v has moved


def test_step_not_multiple_of_h_max_ends_exactly_at_t_plus_h(wmr_driver):
    """h = 2.5 h_max gives 3 equal substeps; compare with a scipy solution."""
    from scipy.integrate import solve_ivp

    d = wmr_driver(dict(h_max=0.004, v0=1.0))
    d.set(dict(u_r=2.0, u_l=2.0))
    d.step(0.01)
    # Straight line at heading 0: only v changes, dv/dt = (2 K1 u - 2 K2 v / r)/(r m).
    m = 38.0

    def f(_t, s):
        return [s[1], (2 * 7.2 * 2.0 - 2 * 2.592 * s[1] / 0.15) / 0.15 / m]

    ref = solve_ivp(f, (0, 0.01), [0.0, 1.0], rtol=1e-12, atol=1e-12).y[:, -1]
    y = d.get()
    assert y["x"] == pytest.approx(ref[0], abs=1e-10)
    assert y["v"] == pytest.approx(ref[1], abs=1e-9)


def test_two_instances_are_independent(wmr_driver):
    """Interleaved instances with different parameters and inputs give exactly what each
    gives alone."""
    pa, pb = dict(m_c=30.0, L_a=0.01, h_max=5e-4), dict(F_v_lin=1.0, x0=2.0, theta0=1.0)
    alone_a, alone_b = wmr_driver(pa, "alone_a"), wmr_driver(pb, "alone_b")
    ref_a = [None] * 40
    ref_b = [None] * 40
    for k in range(40):
        alone_a.set(dict(u_r=6.0, u_l=-2.0))
        alone_a.step(H)
        ref_a[k] = alone_a.get()
    for k in range(40):
        alone_b.set(dict(u_r=1.0, u_l=4.0, tau_d_w=0.5))
        alone_b.step(0.05)
        ref_b[k] = alone_b.get()

    a, b = wmr_driver(pa, "a"), wmr_driver(pb, "b")
    for k in range(40):
        a.set(dict(u_r=6.0, u_l=-2.0))
        b.set(dict(u_r=1.0, u_l=4.0, tau_d_w=0.5))
        a.step(H)
        b.step(0.05)
        assert a.get() == ref_a[k]
        assert b.get() == ref_b[k]
