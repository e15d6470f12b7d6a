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
    rng = np.random.default_rng(seed)
    i, j = 10, 12
    q = room.q[i, j]
    belief = rng.dirichlet(np.ones(room.n_chains))
    return rng, q, belief


def test_step_update_matches_the_formula(room):
    rng, q, belief = _setup(room)
    displacement = np.array([0.1, -0.03])
    eps = 0.01
    got = update_belief(belief, room.prior, eps, q, room.betas, room.speeds, room.directions, room.time_step,
                        displacement, 0.03, 1e-3)
    policy = boltzmann(q, room.betas).reshape(-1, room.actions.size)  # (B*G, A)
    expected = []
    for v in room.speeds:
        kernel = action_kernel(displacement, v * room.time_step * room.directions, 0.03)
        expected.append(likelihood(policy, kernel, 1e-3))
    lik = np.concatenate(expected)
    assert np.allclose(got, bayes_update(mix(belief, room.prior, eps), lik), rtol=1e-10, atol=1e-15)


def test_window_update_matches_the_gaussian_formula(room):
    rng, q, belief = _setup(room, 1)
    moments, spread = heading_moments(q, room.betas, room.directions, room.splat_var)
    n = 7
    moments_sum, spread_sum = n * moments, n * spread
    displacement = np.array([0.6, 0.2])
    got = update_belief_window(belief, room.prior, 0.01, moments_sum, spread_sum, n, room.speeds, room.time_step,
                               displacement, 0.05, 50.0)
    ll = []
    for v, speed in enumerate(room.speeds):
        step = speed * room.time_step
        for i in range(len(moments)):
            mean = step * moments_sum[i, :2]
            cov = step**2 * np.array([[moments_sum[i, 2], moments_sum[i, 3]], [moments_sum[i, 3], moments_sum[i, 4]]])
            cov += np.diag(spread_sum[v, i]) + 0.05**2 * np.eye(2)
            r = displacement - mean
            ll.append(-0.5 * (r @ np.linalg.solve(cov, r) + np.log(np.linalg.det(cov))) / n)
    ll = np.array(ll)
    expected = mix(belief, room.prior, 0.01) * np.exp(ll - ll.max())
    assert np.allclose(got, expected / expected.sum(), rtol=1e-9)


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
    rng, q, belief = _setup(room, 2)
    d = np.array(displacement, dtype=float)
    moments, spread = heading_moments(q, room.betas, room.directions, room.splat_var)
    for post in (
        update_belief(belief, room.prior, 0.01, q, room.betas, room.speeds, room.directions, room.time_step, d, 0.03, 1e-3),
        update_belief_window(belief, room.prior, 0.01, 20 * moments, 20 * spread, 20, room.speeds, room.time_step, d,
                             0.05, 7.0),
    ):
        assert np.isfinite(post).all() and (post > 0).all()
        assert post.sum() == pytest.approx(1.0)


def test_one_step_cannot_wipe_out_a_hypothesis(room):
    rng, q, belief = _setup(room, 3)
    moments, spread = heading_moments(q, room.betas, room.directions, room.splat_var)
    post = update_belief_window(belief, room.prior, 0.0, moments, spread, 1, room.speeds, room.time_step,
                                np.array([50.0, 0.0]), 0.05, 7.0)
    ratio = (post / belief) / (post / belief).max()
    assert ratio.min() >= np.exp(-7.0) * (1 - 1e-9)


def test_mixing_fraction():
    assert mixing_fraction(0.1, 0.0) == 0.0
    assert mixing_fraction(0.1, 1.0) == pytest.approx(1 - np.exp(-0.1))
    assert mixing_fraction(0.1, -5.0) == 0.0
