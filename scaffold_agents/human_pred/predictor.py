"""The per-human predictor: observe positions, infer (v, beta, theta), predict occupancy.

:class:`PredictionModel` holds everything static, computed once per fleet and
shared by every human: the grid, the walking distances to each goal, the
Q-table and the Boltzmann policy of every (beta, theta) at every cell.
:class:`HumanPredictor` is the small per-human state (the belief and the
latest observations). The math of each part is in its module: model (Q and
the policy), inference (the belief), propagation (the grids), risk (queries).

Time. ``observe(t, xy)`` may come at any rate and irregular intervals; the
belief is updated once per model step ``dt`` of observation time (positions
between observations are linearly interpolated). By default the evidence of a
step is the displacement over the last ``evidence_window_s`` (the prediction
horizon) compared with each chain's own multi-step prediction along the path
walked (:func:`~scaffold_agents.human_pred.inference.update_belief_window`);
``evidence="step"`` uses the single-step action match instead. A gap longer
than ``max_gap_s``, or a jump faster than ``teleport_speed_mps``, is not
evidence: the belief only mixes for the elapsed time and the track restarts
from the new position. ``predict(t_now)`` starts at the latest observation
``t_obs`` and covers at least ``[t_now, t_now + horizon]`` (more steps when the
observation is old, up to one extra horizon).

Chains. The belief ranges over (walking-speed class v, beta, theta). The
forward propagation runs one chain per (beta, theta) pair, walking at that
pair's mixture of speed classes, and only the pairs that carry mass: the
heaviest ones (weight >= ``min_chain_weight``, at most ``max_chains``). The
mass of all the others is not dropped and not assumed to follow any one
model: it is spread evenly over the free cells the human can reach by each
step (a disc growing at the fastest speed class). Right after the first
observation, when the belief is still the prior, that disc carries most of
the mass: the honest answer to "where can a person we know nothing about be?".

Standing and the unexplained. One speed class is 0 m/s: a person standing
still is explained by it (its prior mass is at the highest beta, so a stander
keeps a confident beta), and all of its mass is one more chain that stays
where the human is (with the HMM switching, so some of it walks off). The
belief also has an "unexplained" state (``unexplained``; inference.py: the
best chain's fit against its own 95 % contour): motion no chain explains moves
mass there, the prediction spreads it over a reach disc at 1.25 times the
observed speed (at least the fastest class), and it counts as the lowest beta.

Two more sources of spread, both measured to be needed on real pedestrians
(docs/prediction.md): the hidden state may switch during the prediction as in
the belief's own hidden-Markov model (``switch_in_prediction``), and every
grid is averaged over a persistent heading error that grows like sqrt(t)
(``heading_wander_rad_per_sqrt_s``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

from scaffold_agents.human_pred.grid import ArenaGrid, Box2
from scaffold_agents.human_pred.inference import (
    heading_moments,
    marginals,
    mix,
    mixing_fraction,
    update_belief,
    update_belief_window,
)
from scaffold_agents.human_pred.model import ActionSet, boltzmann, q_table
from scaffold_agents.human_pred.propagation import (
    add_reach_disc,
    edge_cells,
    heading_wander,
    propagate,
    speed_stretch,
    split_offsets,
    stencil_slots,
    summed_area_tables,
)
from scaffold_agents.human_pred.shortest_path import VisibilityGraph


class PredictionError(ValueError):
    """A predictor was given input it must not use; its state is unchanged."""


class InvalidObservation(PredictionError):
    """An observation is not finite, has the wrong shape, or goes back in time."""


class ObservationOutsideArena(InvalidObservation):
    """An observed position lies outside the arena."""


class NoObservation(PredictionError):
    """``predict`` was called before any observation."""


@dataclass(frozen=True)
class HumanPrediction:
    """One human's predicted occupancy: one grid per step over a square window.

    ``occupancy[k, a, b]`` is the probability that the human's centre is in
    window cell (a, b) at ``times[k]``; the cell covers
    ``[origin_x + a h, origin_x + (a + 1) h) x [origin_y + b h, origin_y + (b + 1) h)``.
    ``occupancy[k].sum() + leaked[k] == 1``.
    """

    human_id: str | None
    times: np.ndarray  # (S,) absolute, times[k] = observed_at + k * time_step
    occupancy: np.ndarray  # (S, W, W) float32
    leaked: np.ndarray  # (S,) mass that left the window by step k
    summed_area: np.ndarray  # (S, W + 1, W + 1) float64
    origin: tuple[float, float]
    resolution: float
    time_step: float
    reach_speed_mps: float
    position: tuple[float, float]
    observed_at: float
    expected_beta: float
    expected_speed_mps: float
    beta_probabilities: np.ndarray  # (B,)
    goal_probabilities: np.ndarray  # (G,)
    most_likely_goal: tuple[float, float]
    most_likely_goal_index: int
    n_chains_propagated: int
    # Belief mass not propagated by a chain but spread over the reachable disc.
    unpropagated_mass: float
    # Belief in "the model explains none of this motion" (spread on the reach disc, counted as the lowest beta).
    unexplained_probability: float = 0.0
    # Belief that the human stands still (the 0 m/s speed class).
    standing_probability: float = 0.0
    # Speed over the evidence window (or the last 0.5 s if faster), m/s.
    observed_speed_mps: float = 0.0

    @property
    def horizon_end(self) -> float:
        return float(self.times[-1])

    def status(self) -> dict:
        """A small summary for the robot's status message."""
        return {
            "human": self.human_id,
            "observed_at": self.observed_at,
            "position": list(self.position),
            "expected_beta": self.expected_beta,
            "expected_speed_mps": self.expected_speed_mps,
            "most_likely_goal": list(self.most_likely_goal),
            "goal_probability": float(self.goal_probabilities[self.most_likely_goal_index]),
        }


@dataclass(frozen=True)
class ModelSettings:
    """Numbers the fleet file does not set, with the reasons for their defaults."""

    n_headings: int = 8
    # Speed classes the belief ranges over, as fractions of the model speed: 0 (standing,
    # a hypothesis of its own) and geometric steps of 1.25 from a slow stroll (0.46 m/s at
    # 1.4) through a jog (2.19) to a run (2.73 m/s). Classes faster than one cell per step
    # need a 5 x 5 stencil; a prediction uses it only when such a class holds mass.
    speed_factors: tuple[float, ...] = (0.0,) + tuple(1.25**k for k in range(-5, 4))
    # Prior mass of the "unexplained" state (motion no chain explains; see inference.py).
    unexplained_prior: float = 0.05
    # Mahalanobis distance squared of the best chain beyond which the motion counts as
    # unexplained: chi-square(2) 95 %, the level of the credible sets we are scored on.
    fit_threshold: float = 5.99
    # The unexplained mass is spread on a disc growing at this times the observed speed (at
    # least the fastest class): a constant-speed person stays well inside its 95 % set.
    unexplained_reach_factor: float = 1.25
    # A propagated chain ignores speed classes holding less than this much of the belief
    # (its mass walks the chain's other speeds): the mixing floor puts ~2e-5 on every chain,
    # and a pair's floor run share alone would otherwise always ask for the run stencil.
    min_speed_mass: float = 1e-4
    # The 5 x 5 run stencil costs ~3x a 3 x 3 one for every chain: it is used only when the
    # run classes hold this much of the belief and the human is observed moving faster
    # than the fastest one-cell-a-step class (2.19 m/s); otherwise their mass walks that
    # class. Low-beta random walkers explain an ordinary walk with a fast speed and would
    # otherwise ask for it in every prediction.
    run_stencil_mass: float = 0.1
    # Paths keep this far from obstacle corners (about a human's radius).
    clearance_m: float = 0.3
    # Evidence: "window" compares the displacement over the last evidence_window_s with
    # each chain's multi-step prediction; "step" matches each dt displacement to an action.
    evidence: str = "window"
    # None: the prediction horizon, the time scale the predictions must be right on.
    evidence_window_s: float | None = None
    # Tracking and body-sway noise added to the window displacement's spread (m).
    window_noise_m: float = 0.05
    # A turn inside the evidence window (someone who reached a door and walks back): when the
    # walk since the window's farthest point and the walk to it are both this long (m) and
    # turn by more than 120 degrees, the window restarts at that point. Otherwise for a whole
    # window the displacement is the round trip's remainder, which no goal explains (a 1.4 m/s
    # turnaround kept the old goal at beta 9.7 for 1 s, then fell to beta 2 for 3 s).
    turn_reset_m: float = 0.3
    # Spread the grids along the path by the speed the belief is unsure of (see speed_stretch).
    speed_stretch: bool = True
    # Persistent heading drift added to every prediction (rad per sqrt(s)); 0.106 is
    # 0.15 rad (8.6 deg) of heading error after 2 s.
    heading_wander_rad_per_sqrt_s: float = 0.106
    # The hidden (beta, theta) may switch during the prediction, at the mixing rate.
    switch_in_prediction: bool = True
    # Weight of the grid's own numerical spread in the window evidence (1: all of it).
    grid_spread_in_evidence: float = 1.0
    # One step's evidence moves the odds between two chains by at most e^this.
    max_log_odds: float = 7.0
    # "step" evidence: spread of the displacement-to-action match; None: 0.2 of a step.
    action_noise_m: float | None = None
    # "step" evidence: likelihood floor for displacements no action explains.
    outlier: float = 1e-3
    max_chains: int = 16
    # Stop adding chains once they hold this much of the belief.
    chain_mass: float = 0.99
    min_chain_weight: float = 1e-3
    # Longer observation gaps are not interpolated.
    max_gap_s: float = 1.0
    # Faster apparent motion between two observations is a tracking jump, not walking.
    teleport_speed_mps: float = 6.0


class ChainSelection(NamedTuple):
    """What one prediction propagates (see :meth:`PredictionModel.select_chains`)."""

    pairs: np.ndarray  # (n,) (beta, theta) pair index b * G + g
    weights: np.ndarray  # (n,) belief mass of each pair (its moving classes)
    speed_mix: np.ndarray  # (n, V) each pair's distribution over speed classes
    stand: float  # belief mass of the standing class (0 if below min_chain_weight)
    radius: int  # stencil radius the chains' speeds need
    rest: float  # mass for the reach disc
    rest_reach_mps: float  # the disc's speed: 99 % of the rest's mass walks no faster


class PredictionModel:
    """The static part of the predictor, shared by all humans of a fleet."""

    def __init__(
        self,
        arena_min: tuple[float, float],
        arena_max: tuple[float, float],
        obstacles: Sequence[Box2],
        goals: Sequence[tuple[float, float]],
        betas: Sequence[float],
        resolution_m: float = 0.25,
        horizon_s: float = 2.0,
        time_step_s: float = 0.1,
        speed_mps: float = 1.4,
        mixing_per_s: float = 0.1,
        prior: np.ndarray | None = None,
        settings: ModelSettings = ModelSettings(),
    ) -> None:
        self.settings = settings
        self.grid = ArenaGrid.build(arena_min, arena_max, obstacles, resolution_m)
        self.graph = VisibilityGraph(arena_min, arena_max, obstacles, settings.clearance_m)
        self.goals = np.asarray(goals, dtype=np.float64).reshape(-1, 2)
        if len(self.goals) == 0:
            raise ValueError("at least one candidate goal is needed")
        if not (self.grid.contains(self.goals).all() and np.isfinite(self.goals).all()):
            raise ValueError("every candidate goal must be inside the arena")
        if self.grid.point_in_obstacle(self.goals).any():
            raise ValueError("a candidate goal is inside an obstacle")
        self.betas = np.asarray(betas, dtype=np.float64)
        if self.betas.ndim != 1 or len(self.betas) == 0 or not (self.betas > 0).all():
            raise ValueError("betas must be a non-empty list of positive numbers")
        if not (time_step_s > 0 and horizon_s > 0 and speed_mps > 0 and mixing_per_s >= 0):
            raise ValueError("time step, horizon and speed must be positive, mixing non-negative")
        self.time_step = float(time_step_s)
        self.n_steps = int(round(horizon_s / time_step_s))
        if self.n_steps < 1 or abs(self.n_steps * time_step_s - horizon_s) > 1e-6:
            raise ValueError(f"horizon {horizon_s} s must be a whole number of time steps {time_step_s} s")
        self.horizon = self.n_steps * self.time_step
        self.speed = float(speed_mps)
        self.mixing_per_s = float(mixing_per_s)
        self.actions = ActionSet(settings.n_headings)
        self.step_length = self.speed * self.time_step
        self.speeds = self.speed * np.asarray(settings.speed_factors, dtype=np.float64)
        if self.speeds.ndim != 1 or not (self.speeds >= 0).all() or not (self.speeds > 0).any():
            raise ValueError("speed_factors must be >= 0 with at least one positive")
        if (self.speeds == 0).sum() > 1:
            raise ValueError("at most one speed factor may be 0 (the standing class)")
        # The standing class (-1: none): its chains predict no motion.
        self.stand_class = int(np.flatnonzero(self.speeds == 0)[0]) if (self.speeds == 0).any() else -1
        self.reach_speed = float(self.speeds.max())
        self.action_noise = settings.action_noise_m or 0.2 * self.step_length
        if settings.evidence not in ("window", "step"):
            raise ValueError(f"evidence must be 'window' or 'step', got {settings.evidence!r}")
        if not (0.0 <= settings.unexplained_prior < 1.0 and settings.unexplained_reach_factor >= 1.0):
            raise ValueError("unexplained_prior must be in [0, 1) and unexplained_reach_factor >= 1")
        window_s = settings.evidence_window_s if settings.evidence_window_s is not None else horizon_s
        self.evidence_steps = max(1, int(round(window_s / self.time_step)))
        self.shape = (len(self.speeds), len(self.betas), len(self.goals))
        self.prior, self.prior_unexplained = self._build_prior(prior)
        self.mixing_step = mixing_fraction(self.mixing_per_s, self.time_step)
        self._build_policy()
        self._build_stencils()
        self.directions = self.actions.directions

    def _build_prior(self, prior: np.ndarray | None) -> tuple[np.ndarray, float]:
        """The chains' prior (summing to 1 - the unexplained prior) and the unexplained prior.

        Uniform unless given (betas x goals, broadcast over speeds, or the full cube). The
        standing class's mass sits at the highest beta only: standing is a deliberate
        behaviour, and with no motion beta could not be learnt from it anyway (a stander
        spread over all betas would report the prior's mean beta, not confidence).
        """
        n_chains = int(np.prod(self.shape))
        if prior is None:
            cube = np.ones(self.shape)
        else:
            prior = np.asarray(prior, dtype=np.float64)
            if prior.size == len(self.betas) * len(self.goals):
                prior = np.broadcast_to(prior.reshape(1, -1), (len(self.speeds), prior.size))
            prior = np.ascontiguousarray(prior, dtype=np.float64).reshape(-1)
            if prior.shape != (n_chains,) or not np.isfinite(prior).all() or (prior < 0).any() or prior.sum() <= 0:
                raise ValueError("prior must be betas x goals (or speeds x betas x goals) non-negative numbers")
            cube = prior.reshape(self.shape).copy()
        if self.stand_class >= 0:
            top = int(np.argmax(self.betas))
            stand = cube[self.stand_class].sum(axis=0)
            cube[self.stand_class] = 0.0
            cube[self.stand_class, top] = stand
        u = float(self.settings.unexplained_prior)
        return (1.0 - u) * cube.reshape(-1) / cube.sum(), u

    def _build_policy(self) -> None:
        """Q-table, every (beta, theta)'s policy, and the rows for switched and standing mass."""
        # Q is in steps at the model speed; the slower and faster classes use the same
        # preferences (to first order Q only depends on the heading).
        # Goals sit at the centre of their cell: Q is evaluated at cell centres, and only
        # there does "stay" win for a human standing at the goal.
        cells = [self.grid.free_cell_of(goal) for goal in self.goals]
        self.goal_cells = np.array(cells, dtype=np.int64)
        self.goal_points = np.column_stack(
            [self.grid.cell_centres_x[self.goal_cells[:, 0]], self.grid.cell_centres_y[self.goal_cells[:, 1]]]
        )
        self.q = q_table(self.grid, self.graph, self.goal_points, self.actions, self.step_length)  # (nx, ny, G, A)
        policy = boltzmann(self.q, self.betas)  # (B, nx, ny, G, A)
        policy = np.transpose(policy, (0, 3, 4, 1, 2)).reshape((-1, self.actions.size) + self.grid.shape)
        # One more row: the prior's mixture of every (beta, theta), walked by mass whose
        # hidden state switches during the prediction (see propagate). And one that always
        # stays: the standing chain.
        prior_cube = self.prior.reshape(self.shape)
        pair_prior = prior_cube.sum(axis=0).reshape(-1)
        switched = np.tensordot(pair_prior / pair_prior.sum(), policy, axes=(0, 0))[None]
        stay = np.zeros_like(switched)
        stay[0, 0] = 1.0
        self.policy = np.ascontiguousarray(np.concatenate([policy, switched, stay]), dtype=np.float32)
        self.switch_pair = len(policy)
        self.stand_pair = len(policy) + 1
        self.switch_speed_mix = prior_cube.sum(axis=(1, 2)) / prior_cube.sum()

    def _build_stencils(self) -> None:
        """Bilinear splits of every class's moves, stencil slots per radius, the window."""
        moves = self.speeds[:, None, None] * self.time_step * self.actions.directions[None]  # (V, A, 2)
        offsets, self.split_weight = split_offsets(moves, self.grid.resolution)
        # Cells a class's move can reach (0 for standing): 1 up to one cell per step, else 2+.
        used = self.split_weight > 1e-12
        self.class_radius = np.array([np.abs(o[u]).max(initial=0) for o, u in zip(offsets, used)], dtype=np.int64)
        self.stencil_radius = int(self.class_radius.max())
        self.split_slots = {r: stencil_slots(offsets, r) for r in range(1, self.stencil_radius + 1)}
        self.edges = {r: edge_cells(self.grid.free, r) for r in range(1, self.stencil_radius + 1)}
        # The switched mass walks the prior's speeds; without the run stencil, the slower ones.
        slow = self.class_radius <= 1
        self.fastest_slow_class = int(np.flatnonzero(slow)[np.argmax(self.speeds[slow])])
        self.switch_speed_mix_slow = np.where(slow, self.switch_speed_mix, 0.0) / self.switch_speed_mix[slow].sum()
        # Variance (x, y) the bilinear split adds to one move of each speed class (V, A, 2).
        frac = np.mod(moves / self.grid.resolution, 1.0)
        self.splat_var = self.grid.resolution**2 * frac * (1.0 - frac) * self.settings.grid_spread_in_evidence
        if self.stand_class >= 0:
            # A stander's prediction is its point split over the cells around it: the evidence
            # allows it about half a cell of sway over a full window.
            self.splat_var[self.stand_class] = (0.5 * self.grid.resolution) ** 2 / self.evidence_steps
        # The window holds where a person one ladder step (x 1.25) faster than the fastest
        # class can be at the horizon, so that class's spread and a slightly faster runner's
        # unexplained disc fit (but never more than the R * steps cells the grid can reach);
        # mass past it is counted as leaked.
        far = self.settings.unexplained_reach_factor * self.reach_speed * self.horizon
        reach_cells = math.ceil(far / self.grid.resolution - 1e-9) + 1
        self.window_radius = min(self.stencil_radius * self.n_steps, max(self.n_steps, reach_cells))
        self.window_size = 2 * self.window_radius + 1

    @property
    def n_chains(self) -> int:
        return int(np.prod(self.shape))

    def select_chains(self, belief: np.ndarray, unexplained: float = 0.0,
                      observed_speed: float = math.inf) -> ChainSelection:
        """(beta, theta) chains to propagate, their weights and speed mixtures, and the mass left over.

        The heaviest pairs, until they (and the standing chain) hold ``chain_mass`` of
        the belief, at most ``max_chains``, each with weight >= ``min_chain_weight``.

        A propagated chain is a (beta, theta) pair walking at the belief's mixture of
        its *moving* speed classes (each step's speed drawn from it; the speed spread
        this loses is put back by the speed stretch), which keeps the number of chains
        to propagate at most beta x theta. Classes holding less than ``min_speed_mass``
        of the belief are dropped from a chain's mixture. The standing
        mass of every pair is one more chain that stays where the human is: mixed into
        the walkers, standing and walking would blur into a slow walk that is neither.
        """
        s = self.settings
        cube = belief.reshape(len(self.speeds), -1)  # (V, B * G)
        moving = cube.copy()
        stand = 0.0
        if self.stand_class >= 0:
            stand = float(cube[self.stand_class].sum())
            moving[self.stand_class] = 0.0
        if stand < s.min_chain_weight:
            stand = 0.0
        pair = moving.sum(axis=0)
        order = np.argsort(-pair, kind="stable")[: s.max_chains]
        # Enough chains for chain_mass of the belief (the rest goes to the reach disc).
        target = s.chain_mass * (1.0 - unexplained) - stand
        enough = int(np.searchsorted(np.cumsum(pair[order]), target) + 1) if target > 0 else 0
        order = order[:enough]
        keep = order[pair[order] >= s.min_chain_weight]
        if len(keep) == 0 and stand == 0.0:
            keep = order[:1] if len(order) else np.argsort(-pair, kind="stable")[:1]
        weights = pair[keep]
        held = moving[:, keep].T.copy()  # (n, V)
        fast = self.class_radius > 1
        slow_enough = observed_speed < self.speeds[self.fastest_slow_class]
        if fast.any() and (held[:, fast].sum() < s.run_stencil_mass or slow_enough):
            held[:, self.fastest_slow_class] += held[:, fast].sum(axis=1)
            held[:, fast] = 0.0
        mix = np.where(held >= s.min_speed_mass, held, 0.0)
        # A pair whose every class is below the floor keeps its heaviest one.
        top = np.argmax(held, axis=1)
        mix[np.arange(len(keep)), top] = held[np.arange(len(keep)), top]
        mix /= np.maximum(mix.sum(axis=1, keepdims=True), 1e-300)
        radius = int(self.class_radius[(mix > 0).any(axis=0)].max(initial=1))
        rest = max(0.0, 1.0 - unexplained - float(weights.sum()) - stand)
        # The disc walks as fast as 99 % of the mass it stands for (as the chains hold 99 %
        # of the belief): mostly mixing-floor mass, whose run share alone would set the reach.
        left = cube.sum(axis=1) - moving[:, keep].sum(axis=1)
        if stand > 0.0:
            left[self.stand_class] = 0.0
        left = np.maximum(left, 0.0)
        reach = self.reach_speed
        if left.sum() > 0.0:
            order_v = np.argsort(self.speeds, kind="stable")
            share = np.cumsum(left[order_v]) / left.sum()
            reach = float(self.speeds[order_v[min(int(np.searchsorted(share, s.chain_mass)), len(share) - 1)]])
        reach = max(reach, float(self.speeds[self.speeds > 0].min()))
        return ChainSelection(keep.astype(np.int64), weights, np.ascontiguousarray(mix), stand, max(radius, 1), rest,
                              reach)


class HumanPredictor:
    """Belief and prediction for one human. Not thread-safe; time is always an argument."""

    def __init__(self, model: PredictionModel, human_id: str | None = None) -> None:
        self.model = model
        self.human_id = human_id
        self.belief = model.prior.copy()
        # Mass of the "unexplained" state; belief.sum() + unexplained == 1.
        self.unexplained = model.prior_unexplained
        self.observed_speed = 0.0
        self._last_t: float | None = None
        self._last_xy = np.zeros(2)
        self._ref_t = 0.0
        self._ref_xy = np.zeros(2)
        # Window evidence: positions at the last evidence_steps + 1 model steps and the
        # heading moments of every (beta, theta) at the last evidence_steps of them (rings).
        self._ticks = np.zeros((model.evidence_steps + 1, 2))
        n_pairs = len(model.betas) * len(model.goals)
        self._moments = np.zeros((model.evidence_steps, n_pairs, 5))
        self._spread = np.zeros((model.evidence_steps, len(model.speeds), n_pairs, 2))
        self._moments_sum = np.zeros(self._moments.shape[1:])
        self._spread_sum = np.zeros(self._spread.shape[1:])
        self._n_ticks = 0
        self._window_from = 0  # the tick the evidence window may reach back to (a turn restarts it)
        self.n_observations = 0
        self.n_updates = 0
        self.n_track_restarts = 0

    # -- observations -------------------------------------------------------------------

    def _check(self, t: float, xy) -> tuple[float, float, float]:
        try:
            t = float(t)
            if len(xy) != 2:
                raise InvalidObservation(f"position must be (x, y), got {len(xy)} values")
            x, y = float(xy[0]), float(xy[1])
        except (TypeError, ValueError) as exc:
            if isinstance(exc, InvalidObservation):
                raise
            raise InvalidObservation(f"observation must be a time and (x, y) numbers: {exc}") from None
        if not (math.isfinite(t) and math.isfinite(x) and math.isfinite(y)):
            raise InvalidObservation(f"observation must be finite, got t={t}, xy=({x}, {y})")
        grid = self.model.grid
        if not (grid.origin[0] <= x <= grid.arena_max[0] and grid.origin[1] <= y <= grid.arena_max[1]):
            raise ObservationOutsideArena(
                f"position ({x:.3f}, {y:.3f}) is outside the arena "
                f"[{grid.origin[0]}, {grid.arena_max[0]}] x [{grid.origin[1]}, {grid.arena_max[1]}]"
            )
        if self._last_t is not None and t < self._last_t:
            raise InvalidObservation(f"observation at t={t:.6f} is older than the previous one ({self._last_t:.6f})")
        return t, x, y

    def observe(self, t: float, xy) -> None:
        """Add one observed position (metres) at absolute time ``t`` (s).

        Raises a :class:`PredictionError` (a ``ValueError``) for NaN/inf, a
        position outside the arena or a time older than the previous
        observation, and then changes nothing.
        """
        t, x, y = self._check(t, xy)
        self.n_observations += 1
        if self._last_t is None:
            self._restart(t, x, y)
            return
        gap = t - self._last_t
        if gap == 0.0:
            # Same instant again: keep the newest position, nothing to learn from.
            self._last_xy[0], self._last_xy[1] = x, y
            if self._ref_t == t:
                self._ref_xy[0], self._ref_xy[1] = x, y
            return
        jump = math.hypot(x - self._last_xy[0], y - self._last_xy[1])
        s = self.model.settings
        if gap > s.max_gap_s or jump > s.teleport_speed_mps * gap + 2.0 * self.model.grid.resolution:
            eps = mixing_fraction(self.model.mixing_per_s, t - self._ref_t)
            self.belief = mix(self.belief, self.model.prior, eps)
            self.unexplained = float(mix(self.unexplained, self.model.prior_unexplained, eps))
            self.n_track_restarts += 1
            self._restart(t, x, y)
            return
        dt = self.model.time_step
        lx, ly = self._last_xy
        while self._ref_t + dt <= t + 1e-9:
            t_next = self._ref_t + dt
            f = min(max((t_next - self._last_t) / gap, 0.0), 1.0)
            reached = np.array([lx + f * (x - lx), ly + f * (y - ly)])
            self._update(self._ref_xy, reached)
            self._ref_t = t_next
            self._ref_xy = reached
        self._last_t = t
        self._last_xy = np.array([x, y])

    def _restart(self, t: float, x: float, y: float) -> None:
        self._last_t = t
        self._last_xy = np.array([x, y])
        self._ref_t = t
        self._ref_xy = np.array([x, y])
        self._ticks[0] = self._ref_xy
        self._n_ticks = 1
        self._window_from = 0
        self.observed_speed = 0.0
        self._moments[:] = 0.0
        self._spread[:] = 0.0
        self._moments_sum = np.zeros(self._moments.shape[1:])
        self._spread_sum = np.zeros(self._spread.shape[1:])

    def _observed_speed(self, steps: int) -> float:
        """Speed over the evidence window, or over the last 0.5 s when that is faster (a runner speeding up)."""
        size = len(self._ticks)
        now = self._ticks[(self._n_ticks - 1) % size]
        dt = self.model.time_step
        speed = 0.0
        for n in (steps, min(steps, max(1, int(round(0.5 / dt))))):
            then = self._ticks[(self._n_ticks - 1 - n) % size]
            speed = max(speed, float(np.hypot(*(now - then))) / (n * dt))
        return speed

    def _window_steps(self) -> int:
        """Steps in this update's evidence window: the last evidence_steps, or since a turn in them."""
        m = self.model
        steps = min(self._n_ticks - 1 - self._window_from, m.evidence_steps)
        if m.settings.evidence != "window" or steps < 2:
            return max(steps, 0)
        size = len(self._ticks)
        path = self._ticks[(self._n_ticks - 1 - steps + np.arange(steps + 1)) % size]
        out = path[1:] - path[0]
        apex = int(np.argmax(np.einsum("ij,ij->i", out, out))) + 1
        to_apex, back = path[apex] - path[0], path[-1] - path[apex]
        legs = float(np.hypot(*to_apex)), float(np.hypot(*back))
        reach = m.settings.turn_reset_m
        if min(legs) > reach and float(to_apex @ back) < -0.5 * legs[0] * legs[1]:
            self._window_from = self._n_ticks - 1 - steps + apex
            return steps - apex
        return steps

    def _window_sums(self, steps: int) -> tuple[np.ndarray, np.ndarray]:
        """The heading moments and spreads summed over the window's last ``steps`` steps."""
        m = self.model
        if steps >= min(self._n_ticks - 1, m.evidence_steps):
            return self._moments_sum, self._spread_sum  # the whole ring (unfilled slots are zero)
        slots = (self._n_ticks - 2 - np.arange(steps)) % m.evidence_steps
        return self._moments[slots].sum(axis=0), self._spread[slots].sum(axis=0)

    def _update(self, from_xy: np.ndarray, to_xy: np.ndarray) -> None:
        """One model step of evidence: the human went from ``from_xy`` to ``to_xy`` in dt."""
        m = self.model
        size = len(self._ticks)
        self._ticks[self._n_ticks % size] = to_xy
        self._n_ticks += 1
        steps = self._window_steps()
        self.observed_speed = self._observed_speed(steps)
        i, j = m.grid.free_cell_of(from_xy)
        if m.settings.evidence == "window":
            slot = (self._n_ticks - 2) % m.evidence_steps
            moments, spread = heading_moments(m.q[i, j], m.betas, m.directions, m.splat_var)
            # Running window sums: add this step, drop the one it replaces; re-add from
            # scratch once per lap of the ring so rounding cannot accumulate.
            if slot == 0:
                self._moments_sum = self._moments.sum(axis=0)
                self._spread_sum = self._spread.sum(axis=0)
            self._moments_sum += moments - self._moments[slot]
            self._spread_sum += spread - self._spread[slot]
            self._moments[slot] = moments
            self._spread[slot] = spread
            moments_sum, spread_sum = self._window_sums(steps)
            start = self._ticks[(self._n_ticks - 1 - steps) % size]
            self.belief, self.unexplained = update_belief_window(
                self.belief, m.prior, m.mixing_step, moments_sum, spread_sum, steps, m.speeds,
                m.time_step, to_xy - start, m.settings.window_noise_m, m.settings.max_log_odds,
                self.unexplained, m.prior_unexplained, m.settings.fit_threshold,
            )
        else:
            self.belief, self.unexplained = update_belief(
                self.belief, m.prior, m.mixing_step, m.q[i, j], m.betas, m.speeds, m.directions, m.time_step,
                to_xy - from_xy, m.action_noise, m.settings.outlier, self.unexplained, m.prior_unexplained,
            )
        self.n_updates += 1

    # -- prediction ---------------------------------------------------------------------

    def _initial_mass(self, centre: tuple[int, int], i0: int, j0: int, size: int) -> np.ndarray:
        """(size, size) starting distribution: the observed point split bilinearly over cell centres."""
        grid = self.model.grid
        mass = np.zeros((size, size), dtype=np.float64)
        f = (self._last_xy - np.asarray(grid.origin)) / grid.resolution - 0.5
        base = np.floor(f).astype(int)
        frac = f - base
        ci, cj = centre
        for di in (0, 1):
            for dj in (0, 1):
                w = (frac[0] if di else 1 - frac[0]) * (frac[1] if dj else 1 - frac[1])
                i, j = base[0] + di, base[1] + dj
                if not (0 <= i < grid.shape[0] and 0 <= j < grid.shape[1] and grid.free[i, j]):
                    i, j = ci, cj
                a, b = i - i0, j - j0
                if not (0 <= a < size and 0 <= b < size):
                    a, b = ci - i0, cj - j0
                mass[a, b] += w
        return mass

    def _chains(self, sel: ChainSelection) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Policy rows, weights and speed mixtures to propagate: the pairs, the standing chain, the switched one."""
        m = self.model
        chains, weights, speed_mix = sel.pairs, sel.weights, sel.speed_mix
        if sel.stand > 0.0:
            chains = np.append(chains, m.stand_pair)
            weights = np.append(weights, sel.stand)
            speed_mix = np.vstack([speed_mix, np.eye(len(m.speeds))[m.stand_class][None]])
        switch = m.mixing_step if m.settings.switch_in_prediction else 0.0
        if switch > 0.0:
            # Without the run stencil in use, switched walkers walk the slower classes only.
            mix = m.switch_speed_mix if sel.radius > 1 else m.switch_speed_mix_slow
            chains = np.append(chains, m.switch_pair)
            weights = np.append(weights, 0.0)
            speed_mix = np.vstack([speed_mix, mix[None, :]])
        return chains.astype(np.int64), weights, np.ascontiguousarray(speed_mix), switch

    def _propagate(self, sel: ChainSelection, centre: tuple[int, int], n_steps: int) -> tuple[np.ndarray, np.ndarray]:
        """The chains' grids over the window, (S, W, W) and leaked (S,).

        They run on the smallest square around the human that they cannot leave
        (R cells a step, at most the window), then sit in the window; the heading
        wander and the speed stretch are applied there too (shares that would leave
        it stay put: its edge is R cells a step away, farther than a walker gets).
        """
        m = self.model
        r = min(sel.radius * n_steps + 1, m.window_radius)
        size = 2 * r + 1
        i0, j0 = centre[0] - r, centre[1] - r
        chains, weights, speed_mix, switch = self._chains(sel)
        start = self._initial_mass(centre, i0, j0, size)
        initial = (weights[:, None, None] * start[None, :, :]).astype(np.float32)
        sub, leaked = propagate(
            m.policy, m.grid.free, m.edges[sel.radius], chains, speed_mix, m.split_slots[sel.radius],
            m.split_weight, i0, j0, initial, n_steps, sel.radius, switch,
        )
        at = (self._last_xy - np.asarray(m.grid.origin)) / m.grid.resolution - 0.5 - np.array([i0, j0])
        if m.settings.heading_wander_rad_per_sqrt_s > 0.0:
            heading_wander(sub, m.grid.free, i0, j0, float(at[0]), float(at[1]),
                           m.settings.heading_wander_rad_per_sqrt_s, m.time_step)
        if m.settings.speed_stretch:
            speed_stretch(sub, m.grid.free, i0, j0, float(at[0]), float(at[1]), self._speed_error())
        if r == m.window_radius:
            return sub, leaked
        occupancy = np.zeros((n_steps + 1, m.window_size, m.window_size), dtype=np.float32)
        off = m.window_radius - r
        occupancy[:, off : off + size, off : off + size] = sub
        return occupancy, leaked

    def predict(self, t_now: float) -> HumanPrediction:
        """Occupancy grids from the latest observation to at least ``t_now + horizon``."""
        if self._last_t is None:
            raise NoObservation(f"human {self.human_id!r}: predict() before any observation")
        t_now = float(t_now)
        if not math.isfinite(t_now):
            raise PredictionError(f"t_now must be finite, got {t_now}")
        m = self.model
        dt = m.time_step
        lag = max(0, min(m.n_steps, math.ceil((t_now - self._last_t) / dt - 1e-9)))
        n_steps = m.n_steps + lag
        sel = m.select_chains(self.belief, self.unexplained, self.observed_speed)
        centre = m.grid.free_cell_of(self._last_xy)
        occupancy, leaked = self._propagate(sel, centre, n_steps)
        i0, j0 = centre[0] - m.window_radius, centre[1] - m.window_radius
        origin = np.asarray(m.grid.origin) + m.grid.resolution * np.array([i0, j0])
        at = (self._last_xy - origin) / m.grid.resolution - 0.5
        # The unexplained mass: a disc at least as fast as the human is moving.
        reach_u = max(m.reach_speed, m.settings.unexplained_reach_factor * self.observed_speed)
        # Queries are time-dilated at no less than the fastest class, whatever the discs.
        reach = m.reach_speed
        discs = [(sel.rest_reach_mps, sel.rest), (reach_u, self.unexplained)]
        for speed, mass in discs:
            if mass > 0.0:
                reach = max(reach, speed)
                add_reach_disc(occupancy, leaked, m.grid.free, i0, j0, float(at[0]), float(at[1]),
                               speed * dt / m.grid.resolution, mass, centre[0] - i0, centre[1] - j0)
        return self._prediction(occupancy, leaked, origin, reach, sel, n_steps)

    def _speed_error(self) -> float:
        """Relative speed error of the walking mass: the posterior's spread and any excess of the observed speed.

        ``sigma^2 = Var[v] / E[v]^2 + (max(v_obs - E[v], 0) / E[v])^2`` over the moving
        classes, at most 1/sqrt(3) (see :func:`~scaffold_agents.human_pred.propagation.speed_stretch`).
        """
        m = self.model
        p = self.belief.reshape(len(m.speeds), -1).sum(axis=1)
        if m.stand_class >= 0:
            p = p.copy()
            p[m.stand_class] = 0.0
        if p.sum() <= 0.0:
            return 0.0
        p = p / p.sum()
        mean = float(p @ m.speeds)
        var = float(p @ (m.speeds - mean) ** 2)
        excess = max(self.observed_speed - mean, 0.0)
        return min(math.sqrt((var + excess * excess) / (mean * mean)), 1.0 / math.sqrt(3.0))

    def _prediction(self, occupancy, leaked, origin, reach: float, sel: ChainSelection,
                    n_steps: int) -> HumanPrediction:
        """The prediction record, with the belief's summaries (the unexplained state as the lowest beta)."""
        m = self.model
        u = self.unexplained
        speeds, betas, goals = marginals(self.belief, *m.shape)
        betas = betas.copy()
        betas[int(np.argmin(m.betas))] += u
        goals = goals / max(goals.sum(), 1e-300)
        best_goal = int(np.argmax(goals))
        n_chains = len(sel.pairs) + int(sel.stand > 0.0) + int(m.settings.switch_in_prediction and m.mixing_step > 0)
        assert self._last_t is not None  # predict() needs an observation first
        return HumanPrediction(
            human_id=self.human_id,
            times=self._last_t + m.time_step * np.arange(n_steps + 1),
            occupancy=occupancy,
            leaked=leaked,
            summed_area=summed_area_tables(occupancy),
            origin=(float(origin[0]), float(origin[1])),
            resolution=m.grid.resolution,
            time_step=m.time_step,
            reach_speed_mps=float(reach),
            position=(float(self._last_xy[0]), float(self._last_xy[1])),
            observed_at=self._last_t,
            expected_beta=float(betas @ m.betas),
            expected_speed_mps=float(speeds @ m.speeds + u * self.observed_speed),
            beta_probabilities=betas,
            goal_probabilities=goals,
            most_likely_goal=(float(m.goals[best_goal, 0]), float(m.goals[best_goal, 1])),
            most_likely_goal_index=best_goal,
            n_chains_propagated=n_chains,
            unpropagated_mass=sel.rest,
            unexplained_probability=float(u),
            standing_probability=float(speeds[m.stand_class]) if m.stand_class >= 0 else 0.0,
            observed_speed_mps=float(self.observed_speed),
        )
