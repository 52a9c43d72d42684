"""Fitted Q-iteration: transition buffers, discounts, and FQI with an exact max equals value iteration."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpjax.value import fqi


def _random_mdp(seed=0, n_states=6, n_actions=3):
    rng = np.random.default_rng(seed)
    nxt = rng.integers(0, n_states, (n_states, n_actions))
    rew = rng.normal(size=(n_states, n_actions))
    return nxt, rew


def _tabular_transitions(nxt, rew, duration=None):
    ns, na = nxt.shape
    s_idx, a_idx = np.meshgrid(np.arange(ns), np.arange(na), indexing="ij")
    s_idx, a_idx = s_idx.ravel(), a_idx.ravel()
    s = np.eye(ns)[s_idx]
    a = np.eye(na)[a_idx]
    sn = np.eye(ns)[nxt[s_idx, a_idx]]
    d = None if duration is None else duration[s_idx, a_idx]
    return fqi.make_transitions(s, a, rew[s_idx, a_idx], sn, duration=d)


def _tabular_regressor(ns, na):
    """Exact tabular 'regression': the mean target of each (s, a) cell."""

    def fit_q(x, y, valid):
        onehot = x[:, :ns].T @ (x[:, ns:] * jnp.where(valid, 1.0, 0.0)[:, None])  # counts (ns, na)
        total = x[:, :ns].T @ (x[:, ns:] * jnp.where(valid, y, 0.0)[:, None])
        return total / jnp.maximum(onehot, 1.0)

    def greedy(table, s_next):
        return jnp.max(s_next @ table, axis=1)  # exact max over the finite action set

    return fit_q, greedy


@pytest.mark.parametrize("host", [False, True])
def test_fqi_exact_max_equals_value_iteration(x64, host):
    nxt, rew = _random_mdp()
    ns, na = nxt.shape
    gamma, n_iter = 0.9, 40
    t = _tabular_transitions(nxt, rew)
    fit_q, greedy = _tabular_regressor(ns, na)
    if host:
        fit_host = lambda x, y, valid: np.asarray(fit_q(x, y, valid))  # noqa: E731
        greedy_host = lambda m, s: np.asarray(greedy(m, s))  # noqa: E731
        res = fqi.fitted_q_iteration(fit_host, greedy_host, t, n_iter, fqi.discount_factors(t, gamma=gamma), host=True)
    else:
        run = jax.jit(lambda t: fqi.fitted_q_iteration(fit_q, greedy, t, n_iter, fqi.discount_factors(t, gamma=gamma)))
        res = run(t)
    v = np.zeros(ns)
    for _ in range(n_iter):  # value iteration, V_{k+1}(s) = max_a r(s, a) + γ V_k(s'(s, a))
        q = rew + gamma * v[nxt]
        v = q.max(axis=1)
    np.testing.assert_allclose(np.asarray(res.model), q, rtol=1e-12, atol=1e-12)
    s_next_idx = np.argmax(np.asarray(t.s_next), axis=1)
    np.testing.assert_allclose(np.asarray(res.v_next), v[s_next_idx], rtol=1e-12, atol=1e-12)
    assert res.metrics["delta_v"].shape == (n_iter,)
    assert int(np.sum(res.metrics["n_nonfinite"])) == 0


def test_smdp_targets_use_exp_minus_beta_d(x64):
    nxt, rew = _random_mdp(1)
    dur = np.random.default_rng(2).uniform(0.5, 3.0, nxt.shape)
    t = _tabular_transitions(nxt, rew, duration=dur)
    beta = 0.2
    phi = fqi.discount_factors(t, beta=beta)
    np.testing.assert_allclose(phi, np.exp(-beta * np.asarray(t.duration)))
    np.testing.assert_allclose(fqi.discount_factors(t, gamma=np.exp(-beta)), phi, rtol=1e-12)
    fit_q, greedy = _tabular_regressor(*nxt.shape)
    res = fqi.fitted_q_iteration(fit_q, greedy, t, 60, phi)
    v = np.zeros(nxt.shape[0])
    for _ in range(60):  # SMDP value iteration (thesis Eq. 7.4)
        q = rew + np.exp(-beta * dur) * v[nxt]
        v = q.max(axis=1)
    np.testing.assert_allclose(np.asarray(res.model), q, rtol=1e-10, atol=1e-10)


def test_targets_terminal_and_invalid_rows():
    t = fqi.make_transitions(
        np.zeros((3, 1)),
        np.zeros((3, 1)),
        [1.0, 2.0, 3.0],
        np.zeros((3, 1)),
        terminal=[False, True, False],
        valid=[True, True, False],
    )
    y = fqi.targets(t, jnp.array([10.0, 10.0, 10.0]), jnp.full((3,), 0.5))
    np.testing.assert_allclose(y, [6.0, 2.0, 0.0])


def test_nonfinite_greedy_value_is_worst_and_counted():
    t = fqi.make_transitions(np.eye(3), np.ones((3, 1)), [0.0, -1.0, -2.0], np.eye(3))

    def fit_q(x, y, valid):
        return y

    def greedy(model, s_next):
        return jnp.array([jnp.nan, -5.0, 1.0])

    res = fqi.fitted_q_iteration(fit_q, greedy, t, 2, jnp.full((3,), 0.9))
    np.testing.assert_allclose(res.v_next, [-5.0, -5.0, 1.0])
    np.testing.assert_array_equal(res.metrics["n_nonfinite"], [1, 1])


def test_append_fills_free_slots_then_overwrites_oldest():
    buf = fqi.empty_transitions(5, 1, 1)

    def batch(values, valid=None):
        v = np.asarray(values, np.float32)[:, None]
        return fqi.make_transitions(v, v, v[:, 0], v, valid=valid)

    buf = fqi.append(buf, batch([1, 2, 3]))
    assert int(fqi.n_valid(buf)) == 3
    buf = fqi.append(buf, batch([4, 5, 6, 7], valid=[True, False, True, True]))  # 5 is masked out
    s = np.asarray(buf.s[:, 0])
    assert 1.0 not in s.tolist()  # the oldest was overwritten
    order = np.argsort(np.asarray(buf.stamp))
    np.testing.assert_array_equal(s[order], [2, 3, 4, 6, 7])  # stamps follow insertion order
    big = fqi.append(fqi.empty_transitions(2, 1, 1), batch([1, 2, 3]))
    np.testing.assert_array_equal(np.sort(np.asarray(big.s[:, 0])), [2, 3])  # only the last C kept


def test_bad_input_raises():
    s = np.zeros((4, 2))
    with pytest.raises(ValueError, match="r has shape"):
        fqi.make_transitions(s, np.zeros((4, 1)), np.zeros(3), s)
    with pytest.raises(ValueError, match="s_next has shape"):
        fqi.make_transitions(s, np.zeros((4, 1)), np.zeros(4), np.zeros((4, 3)))
    with pytest.raises(ValueError, match="a has shape"):
        fqi.make_transitions(s, np.zeros((5, 1)), np.zeros(4), s)
    with pytest.raises(ValueError, match="valid has shape"):
        fqi.make_transitions(s, np.zeros((4, 1)), np.zeros(4), s, valid=np.ones(2, bool))
    t = fqi.make_transitions(s, np.zeros((4, 1)), np.zeros(4), s)
    with pytest.raises(ValueError, match="exactly one"):
        fqi.discount_factors(t)
    with pytest.raises(ValueError, match="gamma"):
        fqi.discount_factors(t, gamma=1.5)
    with pytest.raises(ValueError, match="n_iterations"):
        fqi.fitted_q_iteration(lambda *a: 0.0, lambda *a: 0.0, t, 0, jnp.ones(4))
    with pytest.raises(ValueError, match="capacity"):
        fqi.empty_transitions(0, 1, 1)
