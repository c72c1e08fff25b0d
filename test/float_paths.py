"""What the tests of the written-out float paths share (test_rk4_floats, test_wrench_floats,
test_gears_floats): the random states they step from, and two runs equal bit for bit."""
import numpy as np

LIMIT = 1.55            # rad: the ground contact of the states below


def random_states(model, n=40, seed=1):
    """``(states, inputs)`` as lists: ``n`` random 8-component states, a quarter resting
    on the ground at ``+-LIMIT`` and a quarter pressing beyond it (1.6 rad), and inputs
    within the model's limit."""
    rng = np.random.default_rng(seed)
    lim = model.input_limit
    S = rng.normal(0.0, [0.5, 1.0, 0.4, 2.0, 3.0, 2.0, 1.0, 1.0], (n, 8))
    S[: n // 4, 2] = LIMIT * np.sign(rng.normal(size=n // 4))     # on the ground ...
    S[n // 4: n // 2, 2] = 1.6                                    # ... and beyond it
    U = rng.uniform(-lim, lim, (n, 2))
    return S.tolist(), U.tolist()


def assert_same_run(fast, fast_end, ref, ref_end):
    """Two runs' traces (lists of ``{name: array}``) and end states (lists of arrays)
    equal bit for bit (NaN equal to NaN)."""
    for a, b in zip(fast, ref):
        assert a.keys() == b.keys()
        for key in a:
            assert np.array_equal(a[key], b[key], equal_nan=True), key
    for a, b in zip(fast_end, ref_end):
        assert np.array_equal(a, b, equal_nan=True)
