"""Exact AC-State and ACDF losses of every encoder of a small tabular Ex-BMDP.

A tabular encoder is a partition of the hidden states: every state in a cell gets the
same code. For each partition this module computes, for a uniformly random policy,

* the multi-step inverse loss of horizon ``K`` (AC-State): ``H(a_t | f(x_t), f(x_{t+k}))``
  averaged over ``k = 1..K`` (``k ~ U(1, K)``, as the trainer samples it);
* the ACDF loss: that inverse loss plus the latent forward loss
  ``H(f(x_{t+1}) | f(x_t), a_t)`` (Levine, Stone and Zhang, "Multistep Inverse Is Not
  All You Need", 2024),

either exactly, from the chain's stationary distribution (:func:`population_joints`), or
from counted transitions of sampled trajectories (:func:`counted_joints`; the loss is
then the cross-entropy of held-out counts under the training counts' conditionals).
Every set partition is enumerated (:func:`set_partitions`; 115,975 for 10 states), and
:func:`solve` reports the encoder(s) each objective picks: the coarsest partitions
whose loss is within a tolerance of the minimum (a finer encoder never has a higher
inverse loss, so the learner's bottleneck keeps the coarsest minimiser).

Exogenous noise enters through :func:`product_chain`: the observation state is
``x = (s, e)`` with ``s' = T(s, a)`` and ``e`` a Markov chain of its own, so partitions of
the observation states include encoders that read the noise. Encoders that ignore the
noise have the same losses on the endogenous chain alone (the noise is independent of
the states and actions), which is how chains too large to enumerate are solved.

Example:
    >>> periodic = np.array([[1, 3], [2, 2], [0, 0], [4, 4], [0, 0]])  # two 3-cycles
    >>> solution = solve(endo_chain(periodic), max_k=3)
    >>> [(row.verdict, row.n_cells) for row in solution.rows("acstate")]
    [('wrong', 3), ('wrong', 3), ('wrong', 3)]
    >>> [(row.verdict, row.n_cells) for row in solution.rows("acdf")]
    [('wrong', 4), ('correct', 5), ('correct', 5)]
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.special import xlogy

MAX_EXHAUSTIVE_STATES = 10
"""Bell(10) = 115,975 partitions; Bell(11) would be 678,570."""

OBJECTIVE_NAMES = ("acstate", "acdf")

PROBABILITY_FLOOR = 1e-7
"""Counted losses: a held-out event the training counts never saw costs ``-log`` of this."""


@dataclass(frozen=True)
class TabularChain:
    """States to partition and their action-conditioned dynamics.

    Attributes:
        transition: ``float[A, n, n]``, ``P(x' | x, a)`` (rows sum to 1).
        endo_of: ``int[n]``, the endogenous state of each state (the ground truth).
        noise_of: ``int[n]``, the exogenous state of each state (all 0 without noise).
    """

    transition: np.ndarray
    endo_of: np.ndarray
    noise_of: np.ndarray

    @property
    def n_states(self) -> int:
        return self.transition.shape[1]

    @property
    def n_actions(self) -> int:
        return self.transition.shape[0]

    def truth(self) -> np.ndarray:
        """The true encoder as partition labels: cells are the endogenous states."""
        return canonical(self.endo_of)


def endo_chain(table: np.ndarray) -> TabularChain:
    """The chain of the endogenous states alone, ``table[s, a] = s'`` (deterministic)."""
    table = _check_table(table)
    n, n_actions = table.shape
    transition = np.zeros((n_actions, n, n))
    for a in range(n_actions):
        transition[a, np.arange(n), table[:, a]] = 1.0
    return TabularChain(transition, np.arange(n), np.zeros(n, dtype=np.int64))


def product_chain(table: np.ndarray, noise: np.ndarray) -> TabularChain:
    """Observation states ``x = e * S + s`` of endogenous ``table[s, a]`` and a Markov noise
    chain ``noise[e, e']``, independent of each other.

    Example:
        >>> flip = np.array([[0.75, 0.25], [0.25, 0.75]])
        >>> chain = product_chain(np.array([[1], [0]]), flip)
        >>> chain.transition[0, 0].tolist(), chain.endo_of.tolist()
        ([0.0, 0.75, 0.0, 0.25], [0, 1, 0, 1])
    """
    endo = endo_chain(table)
    noise = np.asarray(noise, dtype=np.float64)
    if noise.ndim != 2 or noise.shape[0] != noise.shape[1] or not np.allclose(noise.sum(1), 1):
        raise ValueError(
            f"noise must be a square row-stochastic matrix (rows sum to 1), got {noise!r}"
        )
    transition = np.stack([np.kron(noise, endo.transition[a]) for a in range(endo.n_actions)])
    n_endo, n_noise = endo.n_states, len(noise)
    return TabularChain(
        transition,
        np.tile(np.arange(n_endo), n_noise),
        np.repeat(np.arange(n_noise), n_endo),
    )


def flip_noise(flip_prob: float) -> np.ndarray:
    """The noise bit that flips with probability ``flip_prob`` each step, as a matrix."""
    return np.array([[1 - flip_prob, flip_prob], [flip_prob, 1 - flip_prob]])


def stationary_distribution(chain: TabularChain) -> np.ndarray:
    """The stationary distribution of the chain under uniformly random actions.

    For an irreducible chain it is unique and it is the long-run visitation frequency of
    one long trajectory (periodic chains included, where the state distribution itself
    never converges).
    """
    policy = chain.transition.mean(axis=0)
    n = chain.n_states
    system = np.vstack([policy.T - np.eye(n), np.ones(n)])
    target = np.zeros(n + 1)
    target[-1] = 1.0
    mu, *_ = np.linalg.lstsq(system, target, rcond=None)
    if np.abs(system @ mu - target).max() > 1e-9 or (mu < -1e-12).any():
        raise ValueError("the chain has no unique stationary distribution (is it irreducible?)")
    return np.clip(mu, 0.0, None) / np.clip(mu, 0.0, None).sum()


def population_joints(chain: TabularChain, max_k: int) -> np.ndarray:
    """``float[max_k, A, n, n]``: ``P(x_t = x, a_t = a, x_{t+k} = x')`` at stationarity."""
    max_k = _check_k(max_k)
    mu = stationary_distribution(chain)
    policy = chain.transition.mean(axis=0)
    joints = np.zeros((max_k, chain.n_actions, chain.n_states, chain.n_states))
    later = np.eye(chain.n_states)  # random steps after the first action
    for k in range(max_k):
        for a in range(chain.n_actions):
            joints[k, a] = mu[:, None] / chain.n_actions * (chain.transition[a] @ later)
        later = later @ policy
    return joints


def random_policy_trajectory(
    chain: TabularChain, steps: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """States ``[steps + 1]`` and uniformly random actions ``[steps]`` of one trajectory
    from a uniformly random start state."""
    states = np.empty(steps + 1, dtype=np.int64)
    actions = rng.integers(chain.n_actions, size=steps)
    states[0] = rng.integers(chain.n_states)
    cumulative = chain.transition.cumsum(axis=2)
    draws = rng.random(steps)
    for t in range(steps):
        row = cumulative[actions[t], states[t]]
        drawn = int(np.searchsorted(row, draws[t] * row[-1], side="right"))
        states[t + 1] = min(drawn, len(row) - 1)
    return states, actions


def counted_joints(
    states: np.ndarray, actions: np.ndarray, n_states: int, n_actions: int, max_k: int
) -> np.ndarray:
    """``float[max_k, A, n, n]`` counts of ``(x_t, a_t, x_{t+k})`` along one trajectory.

    Every ``k`` counts the same start steps ``t < T - max_k + 1`` (as the paper's code
    does), so the horizons weigh the same states.
    """
    max_k = _check_k(max_k)
    states, actions = np.asarray(states, np.int64), np.asarray(actions, np.int64)
    starts = len(actions) - max_k + 1
    if starts < 1:
        raise ValueError(
            f"a trajectory of {len(actions)} steps is too short for max_k={max_k}; "
            "collect more steps or lower max_k"
        )
    counts = np.zeros((max_k, n_actions, n_states, n_states))
    source, action = states[:starts], actions[:starts]
    for k in range(1, max_k + 1):
        flat = (action * n_states + source) * n_states + states[k : starts + k]
        counts[k - 1] = np.bincount(flat, minlength=n_actions * n_states**2).reshape(
            n_actions, n_states, n_states
        )
    return counts


# ------------------------------------------------------------------ partitions
def set_partitions(n: int) -> np.ndarray:
    """``int8[Bell(n), n]``: every partition of ``n`` states as restricted growth strings
    (state 0 in cell 0, each state in an existing cell or the next new one).

    Example:
        >>> set_partitions(3).tolist()
        [[0, 0, 0], [0, 0, 1], [0, 1, 0], [0, 1, 1], [0, 1, 2]]
    """
    if not 1 <= n <= MAX_EXHAUSTIVE_STATES:
        raise ValueError(
            f"exhaustive partitions are for 1..{MAX_EXHAUSTIVE_STATES} states, got {n}; "
            "solve the endogenous chain (endo_chain) of a larger observation chain"
        )
    strings = np.zeros((1, 1), dtype=np.int8)
    for _ in range(1, n):
        top = strings.max(axis=1)
        grown = [
            np.hstack([strings[top + 1 >= v], np.full(((top + 1 >= v).sum(), 1), v, np.int8)])
            for v in range(int(top.max()) + 2)
        ]
        strings = np.vstack(grown)
        strings = strings[np.lexsort(strings.T[::-1])]
    return strings


def canonical(labels: np.ndarray) -> np.ndarray:
    """Relabel cells in order of first appearance (the restricted growth string)."""
    labels = np.asarray(labels)
    _, first, inverse = np.unique(labels, return_index=True, return_inverse=True)
    rank = np.argsort(np.argsort(first))
    return rank[inverse].astype(np.int64)


def cells(labels: np.ndarray) -> list[list[int]]:
    """A partition's cells as sorted lists of states, e.g. ``[[0], [1, 2], [3, 4]]``."""
    labels = canonical(labels)
    return [np.flatnonzero(labels == c).tolist() for c in range(int(labels.max()) + 1)]


def verdict(labels: np.ndarray, truth: np.ndarray) -> str:
    """``"correct"`` (the true partition), ``"too fine"`` (a strict refinement of it) or
    ``"wrong"`` (merges states of different true cells)."""
    labels, truth = canonical(labels), canonical(truth)
    n_cells = int(labels.max()) + 1
    pairs = np.unique(labels * (int(truth.max()) + 1) + truth)
    if len(pairs) > n_cells:
        return "wrong"
    return "correct" if n_cells == int(truth.max()) + 1 else "too fine"


# ------------------------------------------------------------------ losses
def _conditional_cross_entropy(
    train: np.ndarray, held_out: np.ndarray, axis: int, uniform_size: int
) -> np.ndarray:
    """``-sum held_out * log P_train(event | rest)`` over every axis but the leading two,
    per unit of held-out mass; ``axis`` is the predicted variable. Conditions the training
    counts never saw predict uniformly."""
    totals = train.sum(axis=axis, keepdims=True)
    probs = np.divide(train, totals, out=np.full(train.shape, 1.0 / uniform_size), where=totals > 0)
    logs = np.log(np.maximum(probs, PROBABILITY_FLOOR))
    reduce = tuple(range(2, train.ndim))
    mass = held_out.sum(axis=reduce)
    return -(held_out * logs).sum(axis=reduce) / np.where(mass > 0, mass, 1.0)


def _reduce(joint: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """``[P, K, A, m, m]``: the joint of each partition's codes, summed cell by cell."""
    n_partitions, n_max = len(labels), int(labels.max()) + 1
    k, a, n, _ = joint.shape
    one_hot = np.eye(n_max)[labels]  # [P, n, m]
    half = joint.reshape(1, k * a * n, n) @ one_hot  # [P, K*A*n, m]
    half = half.reshape(n_partitions, k * a, n, n_max)
    reduced = np.swapaxes(one_hot, 1, 2)[:, None] @ half  # [P, K*A, m, m]
    return reduced.reshape(n_partitions, k, a, n_max, n_max)


def _conditional_entropy(joint: np.ndarray, axis: int) -> np.ndarray:
    """``H(variable on axis | the others)`` per unit of mass, over every axis but the leading
    two (zero entries cost nothing: ``xlogy``)."""
    reduce = tuple(range(2, joint.ndim))
    mass = joint.sum(axis=reduce)
    both = xlogy(joint, joint).sum(axis=reduce)
    rest = joint.sum(axis=axis)
    given = xlogy(rest, rest).sum(axis=tuple(range(2, rest.ndim)))
    return (given - both) / np.where(mass > 0, mass, 1.0)


def partition_losses(
    train: np.ndarray, labels: np.ndarray, held_out: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Per-horizon inverse losses ``[P, K]`` and forward losses ``[P]`` of each partition.

    Args:
        train: ``[K, A, n, n]`` joints of ``(x_t, a_t, x_{t+k})`` (probabilities or counts).
        labels: ``int[P, n]`` partitions (cell of each state).
        held_out: the joints the losses are measured on (default ``train``: then the
            losses are conditional entropies, exact for population joints).
    """
    held_out = train if held_out is None else held_out
    r_train = _reduce(train, labels)
    r_held = r_train if held_out is train else _reduce(held_out, labels)
    if held_out is train:  # conditional entropies: H(X | Y) = H(X, Y) - H(Y)
        return _conditional_entropy(r_train, axis=2), _conditional_entropy(r_train[:, :1], 4)[:, 0]
    n_actions = train.shape[1]
    inverse = _conditional_cross_entropy(r_train, r_held, axis=2, uniform_size=n_actions)
    forward = _conditional_cross_entropy(  # an unseen (code, action): every code at the floor
        r_train[:, :1], r_held[:, :1], axis=4, uniform_size=round(1 / PROBABILITY_FLOOR)
    )[:, 0]
    return inverse, forward


def _subset_joints(joint: np.ndarray) -> np.ndarray:
    """``[A, 2^n, 2^n]``: the mass of (any state in subset C, action, any state in C')."""
    n = joint.shape[-1]
    member = ((np.arange(2**n)[None, :] >> np.arange(n)[:, None]) & 1).astype(np.float64)
    return member.T[None] @ joint @ member[None]


def _pair_costs(train: np.ndarray, held_out: np.ndarray, population: bool) -> np.ndarray:
    """``[2^n, 2^n]``: the inverse loss's share from the cell pair ``(C, C')`` at one
    horizon (``train``, ``held_out``: ``[A, n, n]``), per unit of held-out mass.

    A partition's loss is the sum over its pairs of cells, so one table serves all.
    """
    t = _subset_joints(train)
    if population:
        return (xlogy(t.sum(0), t.sum(0)) - xlogy(t, t).sum(0)) / train.sum()
    h = _subset_joints(held_out)
    pair = t.sum(0, keepdims=True)
    probs = np.divide(t, pair, out=np.full(t.shape, 1.0 / len(t)), where=pair > 0)
    return -(h * np.log(np.maximum(probs, PROBABILITY_FLOOR))).sum(0) / held_out.sum()


def _forward_costs(
    train: np.ndarray, held_out: np.ndarray, population: bool
) -> tuple[np.ndarray, np.ndarray]:
    """The forward loss's share per cell pair ``[2^n, 2^n]`` and per cell ``[2^n]``
    (``train``, ``held_out``: the ``k = 1`` joints ``[A, n, n]``), per unit of mass."""
    t = _subset_joints(train)
    row = t[:, :, -1]  # the last subset holds every state: the mass of (C, a, anything)
    if population:
        mass = train.sum()
        return -xlogy(t, t).sum(0) / mass, xlogy(row, row).sum(0) / mass
    h = _subset_joints(held_out)
    probs = np.divide(t, row[:, :, None], out=np.zeros(t.shape), where=row[:, :, None] > 0)
    mass = held_out.sum()
    return -(h * np.log(np.maximum(probs, PROBABILITY_FLOOR))).sum(0) / mass, np.zeros(len(row[0]))


def _solve_losses(
    train: np.ndarray, held_out: np.ndarray, partitions: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`partition_losses` of every partition at once, from cell-pair tables: the
    inverse losses ``[P, K]`` and forward losses ``[P]``."""
    population = held_out is train
    n = partitions.shape[1]
    n_cells = partitions.max(axis=1) + 1
    masks = np.zeros((len(partitions), n), dtype=np.int64)
    np.add.at(masks, (np.arange(len(partitions))[:, None], partitions), 1 << np.arange(n))
    groups = [np.flatnonzero(n_cells == m) for m in range(1, n + 1)]
    inverse = np.empty((len(partitions), len(train)))
    forward = np.zeros(len(partitions))

    def pair_sum(table: np.ndarray, rows: np.ndarray, m: int) -> np.ndarray:
        cell = masks[rows, :m]
        return table[cell[:, :, None], cell[:, None, :]].sum(axis=(1, 2))

    for k in range(len(train)):
        table = _pair_costs(train[k], held_out[k], population)
        for m, rows in enumerate(groups, start=1):
            inverse[rows, k] = pair_sum(table, rows, m)
    pairs, singles = _forward_costs(train[0], held_out[0], population)
    for m, rows in enumerate(groups, start=1):
        forward[rows] = pair_sum(pairs, rows, m) + singles[masks[rows, :m]].sum(axis=1)
    return inverse, forward


@dataclass
class Choice:
    """What one objective picks at one horizon.

    Attributes:
        objective: ``"acstate"`` or ``"acdf"``.
        k: the horizon ``K``.
        partitions: the coarsest minimisers (each a list of cells).
        n_cells: their number of cells.
        loss: the minimum loss (nats).
        verdict: of the first minimiser against the truth (see :func:`verdict`);
            ``"tie"`` when the minimisers disagree in verdict.
        truth_loss: the loss of the true encoder.
    """

    objective: str
    k: int
    partitions: list[list[list[int]]]
    n_cells: int
    loss: float
    verdict: str
    truth_loss: float


@dataclass
class Solution:
    """:func:`solve`'s answer: a :class:`Choice` per objective and horizon."""

    n_partitions: int
    truth: list[list[int]]
    choices: list[Choice] = field(default_factory=list)

    def rows(self, objective: str) -> list[Choice]:
        return [c for c in self.choices if c.objective == objective]

    def first_correct_k(self, objective: str) -> int | None:
        """The smallest ``K`` from which the objective picks the truth at every larger
        horizon solved (None if it is wrong at the largest)."""
        first = None
        for choice in self.rows(objective):
            correct = choice.verdict == "correct"
            first = (choice.k if first is None else first) if correct else None
        return first


def solve(
    chain: TabularChain,
    max_k: int,
    truth: np.ndarray | None = None,
    joints: tuple[np.ndarray, np.ndarray] | None = None,
    rtol: float = 1e-9,
) -> Solution:
    """The encoders AC-State and ACDF pick at every horizon ``1..max_k``, over every
    partition of ``chain``'s states.

    Args:
        chain: the states to partition (at most :data:`MAX_EXHAUSTIVE_STATES`).
        max_k: the largest horizon.
        truth: the true partition (default :meth:`TabularChain.truth`).
        joints: ``(train, held_out)`` counted joints (:func:`counted_joints`) instead of
            the exact :func:`population_joints`.
        rtol: a partition ties with the minimum when its loss is within ``rtol`` of it
            (relative; the paper's sampled experiments used 1e-3).
    """
    truth = chain.truth() if truth is None else canonical(truth)
    if joints is None:
        train = held_out = population_joints(chain, max_k)
    else:
        train, held_out = joints
        if train.shape[0] < max_k:
            raise ValueError(f"the joints hold {train.shape[0]} horizons, fewer than max_k={max_k}")
        train, held_out = train[:max_k], held_out[:max_k]
    partitions = set_partitions(chain.n_states).astype(np.int64)
    inverse, forward = _solve_losses(train, held_out, partitions)
    horizon_mean = np.cumsum(inverse, axis=1) / np.arange(1, max_k + 1)
    n_cells = partitions.max(axis=1) + 1
    truth_index = int(np.flatnonzero((partitions == truth).all(axis=1))[0])
    solution = Solution(len(partitions), cells(truth))
    for objective in OBJECTIVE_NAMES:
        extra = forward[:, None] if objective == "acdf" else 0.0
        totals = horizon_mean + extra
        for k in range(max_k):
            loss = totals[:, k]
            best = loss.min()
            tied = loss <= best + rtol * max(abs(best), 1e-12)
            fewest = n_cells[tied].min()
            chosen = np.flatnonzero(tied & (n_cells == fewest))
            verdicts = {verdict(partitions[i], truth) for i in chosen}
            solution.choices.append(
                Choice(
                    objective=objective,
                    k=k + 1,
                    partitions=[cells(partitions[i]) for i in chosen],
                    n_cells=int(fewest),
                    loss=float(best),
                    verdict=verdicts.pop() if len(verdicts) == 1 else "tie",
                    truth_loss=float(loss[truth_index]),
                )
            )
    return solution


def greedy_tie(chain: TabularChain, max_k: int, objective: str, rtol: float = 1e-9) -> np.ndarray:
    """A coarse partition tied with the truth for ``objective`` at horizon ``max_k``, for
    chains too large to enumerate: starting from the true partition, merge any two cells
    while the population loss stays within ``rtol`` of the truth's (greedy, first merge
    found). Returns its labels; the truth itself when no merge keeps the loss, which shows
    only that no *single* merge of the truth ties (the exhaustive :func:`solve` decides).

    Example:
        >>> periodic = np.array([[1, 3], [2, 2], [0, 0], [4, 4], [0, 0]])
        >>> cells(greedy_tie(endo_chain(periodic), 3, "acstate"))  # one of the four ties
        [[0, 1], [2], [3, 4]]
        >>> cells(greedy_tie(endo_chain(periodic), 3, "acdf"))
        [[0], [1], [2], [3], [4]]
    """
    if objective not in OBJECTIVE_NAMES:
        raise ValueError(f"objective must be one of {OBJECTIVE_NAMES}, got {objective!r}")
    joints = population_joints(chain, max_k)

    def losses(labels: np.ndarray) -> np.ndarray:
        inverse, forward = partition_losses(joints, labels)
        return inverse.mean(axis=1) + (forward if objective == "acdf" else 0.0)

    labels = chain.truth()
    bound = losses(labels[None])[0] * (1 + rtol) + 1e-12
    while labels.max() > 0:
        n_cells = int(labels.max()) + 1
        merged = [
            canonical(np.where(labels == j, i, labels))
            for i in range(n_cells)
            for j in range(i + 1, n_cells)
        ]
        keep = np.flatnonzero(losses(np.array(merged)) <= bound)
        if not len(keep):
            break
        labels = merged[keep[0]]
    return labels


def sampled_success(
    chain: TabularChain,
    max_k: int,
    steps: int,
    trials: int,
    seed: int = 0,
    rtol: float = 1e-3,
) -> dict[str, list[float]]:
    """Fraction of ``trials`` sampled experiments in which each objective picks the truth,
    per horizon: each trial counts a training and a held-out trajectory of ``steps``
    random-policy steps and solves on them (the paper's numerical experiments).

    Returns ``{"acstate": [rate at K=1, ...], "acdf": [...]}``.
    """
    rng = np.random.default_rng(seed)
    wins = {name: np.zeros(max_k) for name in OBJECTIVE_NAMES}
    for _ in range(trials):
        joints = tuple(
            counted_joints(
                *random_policy_trajectory(chain, steps, rng),
                chain.n_states,
                chain.n_actions,
                max_k,
            )
            for _ in range(2)
        )
        solution = solve(chain, max_k, joints=joints, rtol=rtol)
        for choice in solution.choices:
            wins[choice.objective][choice.k - 1] += choice.verdict == "correct"
    return {name: (w / trials).tolist() for name, w in wins.items()}


def _check_table(table: np.ndarray) -> np.ndarray:
    table = np.asarray(table)
    if table.ndim != 2 or table.dtype.kind not in "iu":
        raise ValueError(f"table must be an int[n_states, n_actions] array, got {table!r}")
    if table.min() < 0 or table.max() >= len(table):
        raise ValueError(f"table entries must be states 0..{len(table) - 1}, got {table!r}")
    return table.astype(np.int64)


def _check_k(max_k: int) -> int:
    if isinstance(max_k, bool) or not isinstance(max_k, (int, np.integer)) or max_k < 1:
        raise ValueError(f"max_k must be a positive int, got {max_k!r}")
    return int(max_k)
