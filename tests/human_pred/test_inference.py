"""Belief updates: the fused kernels match the written-out formulas and never go NaN."""

from __future__ import annotations

import numpy as np
import pytest

from scaffold_agents.human_pred.inference import (
    action_kernel,
    bayes_update,
    heading_moments,
    likelihood,
    mix,
    mixing_fraction,
    update_belief,
    update_belief_window,
)
from scaffold_agents.human_pred.model import boltzmann


def _setup(room, seed=0):
    """A random joint belief: chains (n_chains,) and the unexplained state's mass (together 1)."""
    rng = np.random.default_rng(seed)
    i, j = 10, 12
    q = room.q[i, j]
    joint = rng.dirichlet(np.ones(room.n_chains + 1))
    return rng, q, joint[:-1], float(joint[-1])


def _joint_posterior(belief, u, room, eps, lik, lik_u):
    """Bayes over the chains and the unexplained state, after mixing toward the joint prior."""
    prior = np.append(room.prior, room.prior_unexplained)
    post = mix(np.append(belief, u), prior, eps) * np.append(lik, lik_u)
    post /= post.sum()
    return post[:-1], post[-1]


def test_step_update_matches_the_formula(room):
    rng, q, belief, u = _setup(room)
    displacement = np.array([0.1, -0.03])
    eps = 0.01
    got, got_u = update_belief(belief, room.prior, eps, q, room.betas, room.speeds, room.directions, room.time_step,
                               displacement, 0.03, 1e-3, u, room.prior_unexplained)
    policy = boltzmann(q, room.betas).reshape(-1, room.actions.size)  # (B*G, A)
    expected = []
    for v in room.speeds:
        kernel = action_kernel(displacement, v * room.time_step * room.directions, 0.03)
        expected.append(likelihood(policy, kernel, 1e-3))
    lik = np.concatenate(expected)
    # The unexplained state's likelihood is the outlier floor alone.
    want, want_u = _joint_posterior(belief, u, room, eps, lik, 1e-3)
    assert np.allclose(got, want, rtol=1e-10, atol=1e-15) and got_u == pytest.approx(want_u, rel=1e-10)
    # Without the unexplained state it is plain Bayes over the chains.
    alone, none = update_belief(belief / belief.sum(), room.prior / room.prior.sum(), eps, q, room.betas, room.speeds,
                                room.directions, room.time_step, displacement, 0.03, 1e-3)
    assert none == 0.0
    assert np.allclose(alone, bayes_update(mix(belief / belief.sum(), room.prior / room.prior.sum(), eps), lik))


def test_window_update_matches_the_gaussian_formula(room):
    rng, q, belief, u = _setup(room, 1)
    moments, spread = heading_moments(q, room.betas, room.directions, room.splat_var)
    n = 7
    moments_sum, spread_sum = n * moments, n * spread
    displacement = np.array([0.6, 0.2])
    got, got_u = update_belief_window(belief, room.prior, 0.01, moments_sum, spread_sum, n, room.speeds,
                                      room.time_step, displacement, 0.05, 50.0, u, room.prior_unexplained, 5.99)
    ll, logdet = [], []
    for v, speed in enumerate(room.speeds):
        step = speed * room.time_step
        for i in range(len(moments)):
            mean = step * moments_sum[i, :2]
            cov = step**2 * np.array([[moments_sum[i, 2], moments_sum[i, 3]], [moments_sum[i, 3], moments_sum[i, 4]]])
            cov += np.diag(spread_sum[v, i]) + 0.05**2 * np.eye(2)
            r = displacement - mean
            ll.append(-0.5 * (r @ np.linalg.solve(cov, r) + np.log(np.linalg.det(cov))) / n)
            logdet.append(np.log(np.linalg.det(cov)))
    ll, logdet = np.array(ll), np.array(logdet)
    # The unexplained state: what the best (allowed) chain's Gaussian gives its own 5.99 contour.
    best = np.argmax(np.where(room.prior > 0, ll, -np.inf))
    ll_u = -0.5 * (5.99 + logdet[best]) / n
    want, want_u = _joint_posterior(belief, u, room, 0.01, np.exp(ll - ll[best]), np.exp(ll_u - ll[best]))
    assert np.allclose(got, want, rtol=1e-9) and got_u == pytest.approx(want_u, rel=1e-9)


def test_heading_moments_are_the_moments_of_the_policy(room):
    q = room.q[20, 20]
    moments, _ = heading_moments(q, room.betas, room.directions, room.splat_var)
    policy = boltzmann(q, room.betas).reshape(-1, room.actions.size)
    mean = policy @ room.directions
    assert np.allclose(moments[:, :2], mean)
    second = np.einsum("ca,ai,aj->cij", policy, room.directions, room.directions)
    assert np.allclose(moments[:, 2], second[:, 0, 0] - mean[:, 0] ** 2)
    assert np.allclose(moments[:, 3], second[:, 0, 1] - mean[:, 0] * mean[:, 1])


@pytest.mark.parametrize("displacement", [[0.0, 0.0], [1e6, -1e6], [1e-300, 0.0], [3.0, 0.0]])
def test_updates_stay_finite_and_normalised_for_any_displacement(room, displacement):
    rng, q, belief, u = _setup(room, 2)
    d = np.array(displacement, dtype=float)
    moments, spread = heading_moments(q, room.betas, room.directions, room.splat_var)
    pu = room.prior_unexplained
    for post, post_u in (
        update_belief(belief, room.prior, 0.01, q, room.betas, room.speeds, room.directions, room.time_step, d, 0.03,
                      1e-3, u, pu),
        update_belief_window(belief, room.prior, 0.01, 20 * moments, 20 * spread, 20, room.speeds, room.time_step, d,
                             0.05, 7.0, u, pu, 5.99),
    ):
        assert np.isfinite(post).all() and (post > 0).all() and 0.0 < post_u < 1.0
        assert post.sum() + post_u == pytest.approx(1.0)


def test_one_step_cannot_wipe_out_a_hypothesis(room):
    rng, q, belief, u = _setup(room, 3)
    moments, spread = heading_moments(q, room.betas, room.directions, room.splat_var)
    post, _ = update_belief_window(belief, room.prior, 0.0, moments, spread, 1, room.speeds, room.time_step,
                                   np.array([50.0, 0.0]), 0.05, 7.0, u, room.prior_unexplained, 5.99)
    ratio = (post / belief) / (post / belief).max()
    assert ratio.min() >= np.exp(-7.0) * (1 - 1e-9)


def test_mixing_fraction():
    assert mixing_fraction(0.1, 0.0) == 0.0
    assert mixing_fraction(0.1, 1.0) == pytest.approx(1 - np.exp(-0.1))
    assert mixing_fraction(0.1, -5.0) == 0.0
