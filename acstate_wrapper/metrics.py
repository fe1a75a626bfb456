"""Scoring discrete codes against the ground-truth endogenous state.

Definitions follow the project spec (section 5) exactly. Everything here reads arrays of
codes, endo states and actions; nothing reads a model.

Example:
    >>> endo = np.array([0, 1, 2, 0, 1, 2, 0])
    >>> codes = np.array([5, 7, 9, 5, 7, 9, 5])    # a perfect, relabelled encoder
    >>> actions = np.array([1, 1, 1, 1, 1, 1])
    >>> mapping = code_to_endo(codes, endo)
    >>> float(endo_state_accuracy(mapping, codes, endo))
    1.0
    >>> float(dynamics_difference_error(codes, endo, actions))
    0.0
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


def cooccurrence(
    endo: np.ndarray, codes: np.ndarray, n_endo: int | None = None, n_codes: int | None = None
) -> np.ndarray:
    """``int64[n_endo, n_codes]`` counts of (endo state, code) over the steps."""
    n_endo = int(endo.max()) + 1 if n_endo is None else n_endo
    n_codes = int(codes.max()) + 1 if n_codes is None else n_codes
    flat = np.bincount(endo * n_codes + codes, minlength=n_endo * n_codes)
    return flat.reshape(n_endo, n_codes)


def code_to_endo(codes: np.ndarray, endo: np.ndarray, n_codes: int | None = None) -> np.ndarray:
    """Each code's most frequent endo state (-1 for codes never seen)."""
    n_codes = max(int(codes.max()) + 1, n_codes or 0)
    counts = cooccurrence(endo, codes, n_codes=n_codes)
    mapping = counts.argmax(axis=0)
    mapping[counts.sum(axis=0) == 0] = -1
    return mapping


def endo_state_accuracy(mapping: np.ndarray, codes: np.ndarray, endo: np.ndarray) -> float:
    """Fraction of steps whose code maps (via ``mapping``) to their true endo state."""
    known = codes < len(mapping)
    predicted = np.full(len(codes), -1)
    predicted[known] = mapping[codes[known]]
    return float(np.mean(predicted == endo))


def exo_probe_accuracy(
    train_codes: np.ndarray,
    train_exo: np.ndarray,
    test_codes: np.ndarray,
    test_exo: np.ndarray,
) -> float:
    """Held-out accuracy of the best probe from discrete codes to an exogenous state.

    The probe predicts each code's most frequent exogenous value on the training
    trajectory (the Bayes-optimal classifier from a discrete code); codes unseen in
    training count as wrong. Near chance means the codes carry no exogenous information.

    Example:
        >>> train_codes, train_exo = np.array([0, 0, 1, 1]), np.array([2, 2, 0, 1])
        >>> exo_probe_accuracy(train_codes, train_exo, np.array([0, 1]), np.array([2, 1]))
        0.5
    """
    return endo_state_accuracy(code_to_endo(train_codes, train_exo), test_codes, test_exo)


def exo_noise_figures(
    train_codes: np.ndarray, train_exo: np.ndarray, test_codes: np.ndarray, test_exo: np.ndarray
) -> dict[str, float]:
    """How little the codes tell a categorical exogenous state (the house's camera
    elevation), in %: ``exo_probe``, the held-out accuracy of :func:`exo_probe_accuracy`;
    ``exo_ignoring``, the paper's exogenous-noise-ignoring accuracy of that probe against
    the chance level of the values seen in training.

    Example:
        >>> codes, exo = np.array([0, 0, 1, 1]), np.array([0, 1, 0, 1])
        >>> exo_noise_figures(codes, exo, codes, exo)
        {'exo_ignoring': 100.0, 'exo_probe': 50.0}
    """
    probe = exo_probe_accuracy(train_codes, train_exo, test_codes, test_exo)
    n_values = len(np.unique(train_exo))
    return {
        "exo_ignoring": 100 * exo_ignoring_accuracy(probe, n_values),
        "exo_probe": 100 * probe,
    }


def exo_ignoring_accuracy(probe_accuracy: float, n_exo_values: int) -> float:
    """The paper's exogenous-noise-ignoring accuracy, ``1 - (E - c) / (1 - c)``.

    ``E`` is :func:`exo_probe_accuracy` (a fraction) and ``c = 1 / n_exo_values`` the
    chance level of uniform exogenous noise: 1 when the codes tell the exogenous state no
    better than chance, 0 when they tell it perfectly. (The paper writes it in percent
    with ``c = 33.33`` for three camera elevations.) A probe below chance on held-out
    data gives slightly more than 1; the value is not clipped.

    Example:
        >>> exo_ignoring_accuracy(1 / 3, 3), exo_ignoring_accuracy(1.0, 3)
        (1.0, 0.0)
    """
    if n_exo_values < 2:
        raise ValueError(f"n_exo_values must be at least 2, got {n_exo_values}")
    chance = 1.0 / n_exo_values
    return 1.0 - (probe_accuracy - chance) / (1.0 - chance)


def reverse_purity(codes: np.ndarray, endo: np.ndarray) -> float:
    """Fraction of steps whose code is their endo state's most frequent code.

    1 means every endo state has a single code; low values show over-splitting.
    """
    counts = cooccurrence(endo, codes)
    return float(counts.max(axis=1).sum() / counts.sum())


def state_parsimony(codes: np.ndarray, endo: np.ndarray) -> float:
    """(# endo states visited) / (# distinct codes used)."""
    return len(np.unique(endo)) / len(np.unique(codes))


def normalise_counts(counts: np.ndarray) -> np.ndarray:
    """Counts as probabilities over the last axis; all-zero rows stay zero."""
    totals = counts.sum(axis=-1, keepdims=True)
    return np.divide(counts, totals, out=np.zeros(counts.shape), where=totals > 0)


def dynamics_difference_error(
    codes: np.ndarray,
    endo: np.ndarray,
    actions: np.ndarray,
    true_next: np.ndarray | None = None,
    valid: np.ndarray | None = None,
) -> float:
    """Dynamics difference error in percent (the paper's DDE).

    For every visited endo (state, action) pair, the learned prediction
    ``P^(g'|g,a) = sum_c P(c|g) sum_c' P(c'|c,a) P(g'|c')`` (all from counts over these
    steps) against the true ``P(g'|g,a)``: exact from ``true_next[g, a]`` when given,
    else counted. The total variation ``0.5 * sum_g' |P^ - P|`` is averaged uniformly
    over the visited pairs and reported times 100.

    Args:
        codes, endo: ``[T+1]`` codes and endo states of each observation.
        actions: ``[T]`` actions between them.
        true_next: optional ``int[n_endo, n_actions]`` deterministic endo dynamics.
        valid: optional ``bool[T]`` marking transitions to count (e.g. not across resets).
    """
    codes, endo, actions = (np.asarray(a, dtype=np.int64) for a in (codes, endo, actions))
    mask = np.ones(len(actions), dtype=bool) if valid is None else np.asarray(valid, bool)
    n_endo = int(endo.max()) + 1
    if true_next is not None:
        n_endo = max(n_endo, len(true_next))
    n_codes, n_actions = int(codes.max()) + 1, int(actions.max()) + 1
    if true_next is not None:
        n_actions = max(n_actions, true_next.shape[1])
    g, a, g2 = endo[:-1][mask], actions[mask], endo[1:][mask]
    c, c2 = codes[:-1][mask], codes[1:][mask]

    p_code_given_endo = normalise_counts(cooccurrence(g, c, n_endo, n_codes).astype(float))
    p_endo_given_code = normalise_counts(cooccurrence(endo, codes, n_endo, n_codes).T.astype(float))
    code_counts = np.zeros((n_codes, n_actions, n_codes))
    np.add.at(code_counts, (c, a, c2), 1.0)
    p_next_code = normalise_counts(code_counts)
    # Contracted one pair of axes at a time (matrix products), never as the one loop
    # over (g, c, a, d, h) that a three-operand einsum runs: with hundreds of states and
    # codes that loop took 24 s of a MiniGrid run's scoring.
    next_endo_given_code = p_next_code @ p_endo_given_code
    predicted = np.tensordot(p_code_given_endo, next_endo_given_code, axes=1)

    visited = np.zeros((n_endo, n_actions), dtype=bool)
    visited[g, a] = True
    if true_next is None:
        true_counts = np.zeros((n_endo, n_actions, n_endo))
        np.add.at(true_counts, (g, a, g2), 1.0)
        truth = normalise_counts(true_counts)
    else:
        truth = np.zeros((n_endo, n_actions, n_endo))
        gs, acts = np.nonzero(visited)
        truth[gs, acts, true_next[gs, acts]] = 1.0
    tv = 0.5 * np.abs(predicted - truth).sum(axis=-1)
    return float(100.0 * tv[visited].mean())


def tabular_inverse_loss(
    table: np.ndarray, labels: np.ndarray, k: int, start: np.ndarray | None = None
) -> float:
    """Bayes-optimal ``k``-step inverse loss (nats) of a tabular encoder under random actions.

    ``table[s, a]`` is a deterministic transition table, ``labels[s]`` the code an encoder
    gives state ``s``. States start from ``start`` (default uniform; the stationary
    distribution gives the loss of one long trajectory), actions are uniform; the loss is
    ``H(a_t | code(s_t), code(s_{t+k}))``, the cross-entropy an ideal inverse model on
    these codes reaches. Two encoders with equal loss are indistinguishable to that
    objective (the paper's one-step counterexample). :mod:`acstate_wrapper.exact_losses`
    computes it for every partition at once.
    """
    n_states, n_actions = table.shape
    n_codes = int(labels.max()) + 1
    # reach[s, a, s']: probability of being in s' after first action a then k-1 random steps
    step = np.zeros((n_states, n_states))
    np.add.at(step, (np.repeat(np.arange(n_states), n_actions), table.ravel()), 1.0 / n_actions)
    later = np.linalg.matrix_power(step, k - 1)
    reach = np.zeros((n_states, n_actions, n_states))
    for a in range(n_actions):
        reach[:, a, :] = later[table[:, a]]
    joint = np.zeros((n_codes, n_actions, n_codes))  # P(code, a, code')
    weights = np.full(n_states, 1.0 / n_states) if start is None else np.asarray(start, float)
    for s in range(n_states):
        np.add.at(joint[labels[s]], (slice(None), labels), reach[s] * weights[s] / n_actions)
    pair = joint.sum(axis=1, keepdims=True)
    mask = joint > 0
    return float(-(joint[mask] * np.log((joint / np.where(pair > 0, pair, 1))[mask])).sum())


def code_mean_observations(codes: np.ndarray, observations: np.ndarray, n_codes: int) -> np.ndarray:
    """``float32[n_codes, *obs_shape]``: the mean observation of each code.

    This is the decoder that minimises squared reconstruction error from a discrete code
    (what a small network trained on the frozen codes converges to), in closed form.
    Codes never seen get the mean of all observations.
    """
    overall = observations.mean(axis=0, dtype=np.float64)
    means = np.broadcast_to(overall, (n_codes, *observations.shape[1:])).astype(np.float32)
    for code in np.unique(codes):
        means[code] = observations[codes == code].mean(axis=0, dtype=np.float64)
    return means


def reconstruction_error(
    means: np.ndarray, codes: np.ndarray, observations: np.ndarray, chunk: int = 1024
) -> float:
    """Root-mean-square error (observation units) of reconstructing each observation by
    its code's row of ``means`` (:func:`code_mean_observations` of the training data).

    High means the codes discard what the observation shows beyond them: exogenous noise
    for a good endogenous encoder (the paper's "image reconstruction error").
    """
    squared = 0.0
    for start in range(0, len(codes), chunk):
        block = observations[start : start + chunk].astype(np.float32)
        squared += float(((block - means[codes[start : start + chunk]]) ** 2).sum())
    return float(np.sqrt(squared / observations.size))


@dataclass
class DiscoveryMetrics:
    """The figures AC-State is judged by (accuracy and purity as fractions, DDE in %)."""

    accuracy: float
    reverse_purity: float
    parsimony: float
    dynamics_error: float
    states_explored: int
    codes_used: int
    steps: int

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def evaluate_codes(
    train_codes: np.ndarray,
    train_endo: np.ndarray,
    test_codes: np.ndarray,
    test_endo: np.ndarray,
    test_actions: np.ndarray,
    true_next: np.ndarray | None = None,
    valid: np.ndarray | None = None,
) -> DiscoveryMetrics:
    """All metrics on a held-out trajectory, codes mapped to states on the training one."""
    mapping = code_to_endo(train_codes, train_endo)
    return DiscoveryMetrics(
        accuracy=endo_state_accuracy(mapping, test_codes, test_endo),
        reverse_purity=reverse_purity(test_codes, test_endo),
        parsimony=state_parsimony(test_codes, test_endo),
        dynamics_error=dynamics_difference_error(
            test_codes, test_endo, test_actions, true_next, valid
        ),
        states_explored=len(np.unique(test_endo)),
        codes_used=len(np.unique(test_codes)),
        steps=len(test_actions),
    )
