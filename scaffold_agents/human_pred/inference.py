"""Bayesian inference of (v, beta, theta) from observed motion, as a hidden Markov model.

The belief ``b[c]`` over chains ``c = (v, beta, theta)`` (flattened
``c = (i_v * B + i_beta) * G + i_theta``; ``v`` is one of a few walking-speed
classes, the step length of chain c is ``l_v = v dt``) is updated once per
model time step ``dt``:

1. Mixing (the hidden state may change): ``b <- (1 - eps) b + eps prior``,
   ``eps = 1 - exp(-mixing_per_s * dt)``. This keeps every chain above a floor,
   so a belief can recover when a human changes goal or stops following the model.
2. Evidence ``b[c] <- b[c] L_c / sum``, one of two kinds:

   * window (the default, :func:`update_belief_window`): ``L_c`` is the
     likelihood of the displacement over the last n steps under chain c's
     central-limit Gaussian along the path walked, tempered by ``1/n``; this
     judges a chain on the time scale its predictions are used on;
   * step (:func:`update_belief`): a soft match of the displacement over one
     step to each action,

         L_c(delta) = sum_u P(u | x; beta, theta) k_u(delta) + outlier,
         k_u(delta) = exp(-|delta - l_v e_u|^2 / (2 sigma^2)).

Both are strictly positive (a covariance floor, an outlier term), so the
normaliser is never zero and nothing is divided by zero.

Standing. One speed class may be 0 m/s (the model's ``stand`` class): its
chains predict no motion, ``N(0, floor^2 I + sway^2 I)`` over the window, so a
person standing still is explained by them and does not lower beta (their prior
mass sits at the highest beta: standing where one is is a deliberate, rational
behaviour; see predictor.py).

Unexplained motion. The evidence above is normalised over chains: on its own it
says which chain is least bad, never that none fits. So the belief has one more
state, "unexplained" (mass ``u``), whose window likelihood is what the best
chain's Gaussian would give a displacement on its own ``fit_threshold``
contour (Mahalanobis distance squared ``m0``):

    log L_u = -(m0 + log det S_best) / 2,   so   L_u / L_best = exp((m^2_best - m0) / 2).

While the best chain explains the displacement better than its own contour
``m0`` (5.99: its 95 % set), ``u`` loses; when even the best chain is off by
more, ``u`` gains, at the rate the excess says. This is an absolute test of fit
inside the same Bayesian update and HMM mixing (``u`` has its prior share and
mixes like every chain). The predictor spreads ``u`` over the reach disc at a
speed at least the observed one, and counts it as the lowest beta.
"""

from __future__ import annotations

import math
from typing import TypeVar

import numpy as np
from numba import njit

_Belief = TypeVar("_Belief", np.ndarray, float)


def mixing_fraction(mixing_per_s: float, elapsed_s: float) -> float:
    """Probability that the hidden (beta, theta) was redrawn from the prior within ``elapsed_s``."""
    return float(-math.expm1(-mixing_per_s * max(elapsed_s, 0.0)))


def mix(belief: _Belief, prior: _Belief, eps: float) -> _Belief:
    """HMM transition toward the prior."""
    return (1.0 - eps) * belief + eps * prior


def action_kernel(displacement: np.ndarray, action_moves: np.ndarray, sigma: float) -> np.ndarray:
    """k_u (A,) = exp(-|delta - move_u|^2 / (2 sigma^2)) for moves (A, 2) in metres."""
    diff = np.asarray(action_moves) - np.asarray(displacement)[None, :]
    return np.exp(-(diff[:, 0] ** 2 + diff[:, 1] ** 2) / (2.0 * sigma * sigma))


def likelihood(policy: np.ndarray, kernel: np.ndarray, outlier: float) -> np.ndarray:
    """L_c (C,) from the chains' action probabilities (C, A) and the kernel (A,)."""
    return policy @ kernel + outlier


def bayes_update(belief: np.ndarray, lik: np.ndarray) -> np.ndarray:
    """Posterior proportional to belief * likelihood (both strictly positive)."""
    post = belief * lik
    return post / post.sum()


def marginals(belief: np.ndarray, n_speeds: int, n_betas: int,
              n_goals: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(speed, beta, goal) marginals of a belief over chains ``(v * B + b) * G + g``."""
    cube = belief.reshape(n_speeds, n_betas, n_goals)
    return cube.sum(axis=(1, 2)), cube.sum(axis=(0, 2)), cube.sum(axis=(0, 1))


@njit(cache=True)
def update_belief(
    belief, prior, eps, q_cell, betas, speeds, directions, time_step, displacement, sigma, outlier,
    unexplained=0.0, prior_unexplained=0.0,
):
    """One HMM step (mixing, then evidence) for every chain, fused; returns (belief, unexplained).

    Chains are ``c = (i_speed * B + i_beta) * G + i_goal``; a chain's moves are
    ``speeds[v] * time_step * directions``. Same result as
    ``bayes_update(mix(belief, prior, eps), likelihood(policy, kernel, outlier))``
    over the chains and the unexplained state, whose likelihood is ``outlier``
    alone (it gains only when no action explains the step). ``belief`` and
    ``unexplained`` together sum to 1, and so do ``prior`` and ``prior_unexplained``.
    """
    n_goals, n_actions = q_cell.shape
    n_betas = betas.shape[0]
    n_speeds = speeds.shape[0]
    kernel = np.empty((n_speeds, n_actions))
    for v in range(n_speeds):
        step = speeds[v] * time_step
        for u in range(n_actions):
            ex = displacement[0] - step * directions[u, 0]
            ey = displacement[1] - step * directions[u, 1]
            kernel[v, u] = np.exp(-(ex * ex + ey * ey) / (2.0 * sigma * sigma))
    policy = np.empty(n_actions)
    post = np.empty_like(belief)
    total = 0.0
    for b in range(n_betas):
        beta = betas[b]
        for g in range(n_goals):
            top = -np.inf
            for u in range(n_actions):
                top = max(top, q_cell[g, u])
            z = 0.0
            for u in range(n_actions):
                policy[u] = np.exp(beta * (q_cell[g, u] - top))
                z += policy[u]
            for v in range(n_speeds):
                s = 0.0
                for u in range(n_actions):
                    s += policy[u] * kernel[v, u]
                c = (v * n_betas + b) * n_goals + g
                value = ((1.0 - eps) * belief[c] + eps * prior[c]) * (s / z + outlier)
                post[c] = value
                total += value
    u = ((1.0 - eps) * unexplained + eps * prior_unexplained) * outlier
    total += u
    for c in range(post.shape[0]):
        post[c] /= total
    return post, u / total


@njit(cache=True)
def heading_moments(q_cell, betas, directions, splat_var):
    """Per-step statistics of every (beta, theta) at one cell, for window evidence.

    Returns ``moments`` (B * G, 5): E[e_x], E[e_y], Var[e_x], Cov[e_x, e_y], Var[e_y]
    of the heading e_u (``directions`` (A, 2), stay = 0) under P(u | x; beta, theta),
    rows ``b * G + g``; and ``spread`` (V, B * G, 2): the expected extra variance
    (x, y) the grid's bilinear split adds to one step at each speed class
    (``splat_var`` (V, A, 2)), so the evidence judges a chain by the spread its
    grid prediction will really have.
    """
    n_goals, n_actions = q_cell.shape
    n_betas = betas.shape[0]
    n_speeds = splat_var.shape[0]
    out = np.empty((n_betas * n_goals, 5))
    spread = np.zeros((n_speeds, n_betas * n_goals, 2))
    weights = np.empty(n_actions)
    for b in range(n_betas):
        beta = betas[b]
        for g in range(n_goals):
            top = -np.inf
            for u in range(n_actions):
                top = max(top, q_cell[g, u])
            z = 0.0
            for u in range(n_actions):
                weights[u] = np.exp(beta * (q_cell[g, u] - top))
                z += weights[u]
            row = b * n_goals + g
            mx = 0.0
            my = 0.0
            sxx = 0.0
            sxy = 0.0
            syy = 0.0
            for u in range(n_actions):
                p = weights[u] / z
                ex = directions[u, 0]
                ey = directions[u, 1]
                mx += p * ex
                my += p * ey
                sxx += p * ex * ex
                sxy += p * ex * ey
                syy += p * ey * ey
                for v in range(n_speeds):
                    spread[v, row, 0] += p * splat_var[v, u, 0]
                    spread[v, row, 1] += p * splat_var[v, u, 1]
            out[row, 0] = mx
            out[row, 1] = my
            out[row, 2] = sxx - mx * mx
            out[row, 3] = sxy - mx * my
            out[row, 4] = syy - my * my
    return out, spread


@njit(cache=True)
def update_belief_window(
    belief, prior, eps, moments, spread, n_steps, speeds, time_step, displacement, floor_std, max_log_odds,
    unexplained=0.0, prior_unexplained=0.0, fit_threshold=np.inf,
):
    """One HMM step from the displacement over the last ``n_steps`` model steps; returns (belief, unexplained).

    ``moments`` (B * G, 5) and ``spread`` (V, B * G, 2) are sums, over the steps of
    the window, of :func:`heading_moments` at the cell the human was in at each
    step. Chain (v, beta, theta)'s displacement over the window is approximated by
    the central-limit Gaussian of its grid prediction along the path actually
    walked: mean ``l_v sum m1``, covariance
    ``l_v^2 sum C + diag(sum spread_v) + floor_std^2 I`` (``l_v = v dt``;
    ``floor_std`` is tracking noise and body sway). The log-likelihood is divided
    by ``n_steps`` (consecutive windows overlap, so each step's evidence counts
    once), and no chain falls more than ``max_log_odds`` behind the best one in a
    single step (a tracking glitch cannot wipe out a hypothesis). The covariance is
    at least ``floor_std^2 I``, so its determinant is never 0.

    The unexplained state (mass ``unexplained``, prior ``prior_unexplained``) has
    the likelihood the best chain's Gaussian gives its own Mahalanobis contour
    ``fit_threshold`` (module docstring), clipped like the chains' to
    ``max_log_odds`` either way; with both its masses 0 it stays 0 (off).
    """
    n_pairs = moments.shape[0]
    n_speeds = speeds.shape[0]
    floor_var = floor_std * floor_std
    scale = 1.0 / max(n_steps, 1)
    loglik = np.empty(n_speeds * n_pairs)
    best = -np.inf
    best_logdet = 0.0
    for v in range(n_speeds):
        step = speeds[v] * time_step
        step2 = step * step
        for i in range(n_pairs):
            a = step2 * moments[i, 2] + spread[v, i, 0] + floor_var
            bxy = step2 * moments[i, 3]
            c = step2 * moments[i, 4] + spread[v, i, 1] + floor_var
            det = a * c - bxy * bxy
            rx = displacement[0] - step * moments[i, 0]
            ry = displacement[1] - step * moments[i, 1]
            maha = (c * rx * rx - 2.0 * bxy * rx * ry + a * ry * ry) / det
            ll = -0.5 * (maha + np.log(det)) * scale
            loglik[v * n_pairs + i] = ll
            # Only chains the prior allows can be "the best" (prior 0: never held).
            if ll > best and prior[v * n_pairs + i] > 0.0:
                best = ll
                best_logdet = np.log(det)
    post = np.empty_like(belief)
    total = 0.0
    for i in range(belief.shape[0]):
        ll = max(loglik[i] - best, -max_log_odds)
        value = ((1.0 - eps) * belief[i] + eps * prior[i]) * np.exp(ll)
        post[i] = value
        total += value
    u = 0.0
    if prior_unexplained > 0.0 or unexplained > 0.0:
        ll_u = -0.5 * (fit_threshold + best_logdet) * scale
        rel = max(min(ll_u - best, max_log_odds), -max_log_odds)
        u = ((1.0 - eps) * unexplained + eps * prior_unexplained) * np.exp(rel)
        total += u
    for i in range(post.shape[0]):
        post[i] /= total
    return post, u / total
