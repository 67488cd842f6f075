"""The event queue (8-ary tournament tree) against a plain argmin, and prefetching."""

import numpy as np
import pytest

from grainpipe import ParameterError, Params, Simulation
from grainpipe import _kernel as K


def _check(qt, qk, qo, N):
    leaves = qt[:N]
    root_t, root_k = qt[qo[-1] - 1], qk[qk.shape[0] - 1]
    assert root_t == leaves.min() or (np.isinf(root_t) and np.isinf(leaves.min()))
    if np.isfinite(root_t):
        assert root_k == int(np.argmin(leaves))  # argmin: the first of equal times
    fresh_t, fresh_k, _ = K.empty_queue(N)
    fresh_t[:N] = leaves
    K.build_from_leaves(fresh_t, fresh_k, qo, N)
    np.testing.assert_array_equal(qt, fresh_t)
    np.testing.assert_array_equal(qk, fresh_k)


@pytest.mark.parametrize("walk", ["_fix_up", "_fix_to_root"])
@pytest.mark.parametrize("N", [2, 3, 7, 8, 9, 63, 64, 65, 520, 4097])
def test_updates_of_adjacent_leaves_keep_the_earliest_pair_at_the_root(N, walk):
    rng = np.random.default_rng(N)
    qt, qk, qo = K.empty_queue(N)
    qt[:N] = rng.choice([0.5, 1.0, 2.0, np.inf], N)  # few values: many ties
    K.build_from_leaves(qt, qk, qo, N)
    _check(qt, qk, qo, N)
    for step in range(600):
        k = int(rng.integers(N)) if step % 5 else int(rng.choice([0, N - 1]))
        changed = {(k - 1) % N, k, (k + 1) % N}
        for j in changed:
            qt[j] = rng.choice([0.25, 0.5, 1.0, 2.0, np.inf, rng.random()])
        if 0 < k < N - 1:
            getattr(K, walk)(k - 1, k + 1, qt, qk, qo)
        else:
            K._fix_wrap(k, N, qt, qk, qo)
        _check(qt, qk, qo, N)


@pytest.mark.parametrize("N", [2, 3, 8, 9, 65, 4097])
def test_retiring_the_root_winner_leaves_the_runner_up_at_the_root(N):
    rng = np.random.default_rng(N + 1)
    qt, qk, qo = K.empty_queue(N)
    qt[:N] = rng.choice([0.5, 1.0, 2.0, 3.0, np.inf], N)
    K.build_from_leaves(qt, qk, qo, N)
    for _ in range(min(N, 300)):
        k = int(qk[-1])
        qt[k] = np.inf
        K._fix_to_root(k, k, qt, qk, qo)
        _check(qt, qk, qo, N)  # includes the pairs stored at inf slots
        qt[k] = rng.choice([0.5, 1.0, 4.0, np.inf])  # as a re-prediction would
        K._fix_up(k, k, qt, qk, qo)
        _check(qt, qk, qo, N)


def test_layout_is_aligned_and_padded():
    for N in (2, 8, 9, 1000, 123_457):
        qt, qk, qo = K.empty_queue(N)
        assert qt.ctypes.data % 64 == 0 and qt.flags.c_contiguous
        assert qo[0] == 0 and qo[-1] - qo[-2] == 1 and qo[-1] == qt.size
        assert np.all(np.diff(qo)[:-1] % K.B == 0) and qo[1] >= N
        assert qk.size == qt.size - qo[1]


@pytest.mark.parametrize("lookahead", [0, 1])
def test_prefetching_changes_no_result(lookahead):
    p = Params(N=700, mu=0.5, nu=0.9, seed=3, t_c=1e-9)
    plain, fetched = Simulation(p, prefetch=0), Simulation(p, prefetch=3)
    fetched.pi[K.Q_LOOKAHEAD] = lookahead  # by default only from 800000 grains on
    la, lb = plain.record_events(200_000), fetched.record_events(200_000)
    np.testing.assert_array_equal(la.time, lb.time)
    np.testing.assert_array_equal(la.pair, lb.pair)
    np.testing.assert_array_equal(plain.velocities, fetched.velocities)


def test_prefetch_setting():
    assert K.default_prefetch(1000) == 0 and K.default_prefetch(100_000) == 0
    assert K.default_prefetch(1_000_000) == 3
    assert not K.default_lookahead(600_000) and K.default_lookahead(1_000_000)
    assert Simulation(Params(N=50, mu=0.5, nu=0.9), prefetch=3).pi[K.Q_LOOKAHEAD] == 0
    with pytest.raises(ParameterError, match="prefetch must be >= 0, got -1"):
        Simulation(Params(N=5, mu=0.5, nu=0.9), prefetch=-1)


@pytest.mark.parametrize("N", [70, 600, 5000, 40_000])
def test_look_ahead_guess_is_the_earliest_pair_outside_the_runner_ups_subtree(N):
    rng = np.random.default_rng(N)
    qt, qk, qo = K.empty_queue(N)
    nlev = qo.shape[0] - 1
    lev0 = max(1, nlev - 1 - K.LOOKAHEAD_LEVELS)
    width = K.B ** lev0  # leaves under r's ancestor at the first level the guess scans
    for _ in range(50):
        qt[:N] = rng.choice([0.25, 0.5, 0.75, 1.0], N) + rng.integers(0, 3, N)  # ties
        K.build_from_leaves(qt, qk, qo, N)
        r = int(qk[-1])
        outside = np.ones(N, dtype=bool)
        outside[(r // width) * width:(r // width + 1) * width] = False
        if not outside.any():
            continue
        times = np.where(outside, qt[:N], np.inf)
        guess = K._guess_next(r, qt, qk, qo)
        # the earliest time there (among equal times any of them: it is only a prefetch)
        assert outside[guess] and qt[guess] == times.min()
