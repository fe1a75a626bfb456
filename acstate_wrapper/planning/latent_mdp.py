"""A count-based tabular MDP over the discrete latent codes of an encoder.

AC-State's encoder turns each observation into one of ``n_codes`` discrete codes. Counting
the transitions ``(code, action, next code)`` along the encoded trajectory gives a
tabular model of the control-endogenous dynamics: transition estimates
``T(c' | c, a)``, visit counts, reachability, and a graph to plan on
(:mod:`acstate_wrapper.planning.planner`). The model reads codes only, never an encoder.

Counts are stored densely as ``int64[n_codes, n_actions, n_codes]``
(``8 * n_codes**2 * n_actions`` bytes: 300 KiB for 80 codes and 6 actions).

Example:
    >>> import numpy as np
    >>> mdp = LatentMDP.from_codes(np.array([0, 1, 2, 1]), np.array([1, 1, 0]),
    ...                            n_codes=3, n_actions=2)
    >>> mdp.n_transitions, mdp.visit_counts().tolist()
    (3, [0, 2, 1])
    >>> mdp.transition_probs()[1, 1].tolist()
    [0.0, 0.0, 1.0]
    >>> mdp.reachable_from(2).tolist()
    [1, 2]
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph

from acstate_wrapper.metrics import normalise_counts
from exo_envs.validation import check_int

if TYPE_CHECKING:
    import networkx as nx


class LatentMDP:
    """Counts of ``(code, action, next code)`` transitions, updated as data arrives.

    Args:
        n_codes: how many discrete codes the encoder emits (ids ``0 .. n_codes-1``).
        n_actions: how many discrete actions the environment has.

    A ``(code, action)`` pair with no recorded transition is *unseen*: its row of
    :meth:`transition_probs` is all zeros, the planner treats it as having no edge, and
    :meth:`value_iteration` gives it value 0.

    Example:
        >>> import numpy as np
        >>> mdp = LatentMDP(n_codes=3, n_actions=2)
        >>> mdp.update(np.array([0, 0, 0]), np.array([1, 1, 1]), np.array([1, 1, 2]))
        >>> mdp.transition_probs()[0, 1].round(3).tolist()
        [0.0, 0.667, 0.333]
    """

    def __init__(self, n_codes: int, n_actions: int) -> None:
        self._n_codes = check_int(n_codes, "n_codes", low=1)
        self._n_actions = check_int(n_actions, "n_actions", low=1)
        self._counts = np.zeros((self._n_codes, self._n_actions, self._n_codes), dtype=np.int64)

    @classmethod
    def from_codes(
        cls,
        codes: np.ndarray,
        actions: np.ndarray,
        n_codes: int,
        n_actions: int,
        valid: np.ndarray | None = None,
    ) -> LatentMDP:
        """The model of one trajectory: ``codes[T+1]`` visited, ``actions[T]`` taken;
        ``valid[T]`` (bool), where given, marks the moves to count: False where
        ``codes[t+1]`` is not where ``actions[t]`` led, such as the first code of the
        next episode after a reset (``trajectory.horizon > 0`` for a random walk)."""
        codes, actions = np.asarray(codes), np.asarray(actions)
        if codes.ndim != 1 or actions.ndim != 1 or len(codes) != len(actions) + 1:
            raise ValueError(
                "from_codes needs codes[T+1] and actions[T] (1-D: one more code than "
                f"actions, codes[t+1] follows actions[t]), got shapes {codes.shape} and "
                f"{actions.shape}"
            )
        keep = np.ones(len(actions), bool) if valid is None else np.asarray(valid, bool)
        if keep.shape != actions.shape:
            raise ValueError(
                f"valid must mark each of the {len(actions)} moves, got shape {keep.shape}"
            )
        mdp = cls(n_codes, n_actions)
        mdp.update(codes[:-1][keep], actions[keep], codes[1:][keep])
        return mdp

    @classmethod
    def from_counts(cls, counts: np.ndarray) -> LatentMDP:
        """A model holding a copy of ``counts[n_codes, n_actions, n_codes]`` (:attr:`counts`)."""
        counts = np.asarray(counts)
        if counts.ndim != 3 or counts.shape[0] != counts.shape[2] or counts.dtype.kind not in "iu":
            raise ValueError(
                "counts must be an integer array of shape (n_codes, n_actions, n_codes), "
                f"got {counts.dtype} {counts.shape}"
            )
        if (counts < 0).any():
            raise ValueError("counts must be non-negative")
        mdp = cls(counts.shape[0], counts.shape[1])
        mdp._counts[:] = counts
        return mdp

    # ------------------------------------------------------------ updates
    def update(self, codes_t: np.ndarray, actions: np.ndarray, codes_next: np.ndarray) -> None:
        """Add the transitions ``codes_t[i] --actions[i]--> codes_next[i]`` (vectorised)."""
        arrays = [np.asarray(x) for x in (codes_t, actions, codes_next)]
        names = ("codes_t", "actions", "codes_next")
        limits = (self._n_codes, self._n_actions, self._n_codes)
        if len({a.shape for a in arrays}) != 1 or arrays[0].ndim != 1:
            shapes = ", ".join(f"{n} {a.shape}" for n, a in zip(names, arrays, strict=True))
            raise ValueError(f"update needs three 1-D arrays of one length, got {shapes}")
        for name, array, limit in zip(names, arrays, limits, strict=True):
            if array.size and array.dtype.kind not in "iu":
                raise TypeError(f"{name} must hold integers, got dtype {array.dtype}")
            if array.size and (array.min() < 0 or array.max() >= limit):
                raise ValueError(
                    f"{name} must lie in [0, {limit}), got values in "
                    f"[{array.min()}, {array.max()}]; does the encoder's n_codes (or the "
                    "env's action count) match this LatentMDP?"
                )
        source, action, target = (a.astype(np.int64) for a in arrays)
        flat = (source * self._n_actions + action) * self._n_codes + target
        np.add.at(self._counts.reshape(-1), flat, 1)

    # ------------------------------------------------------------ queries
    @property
    def n_codes(self) -> int:
        return self._n_codes

    @property
    def n_actions(self) -> int:
        return self._n_actions

    @property
    def counts(self) -> np.ndarray:
        """Read-only view ``int64[n_codes, n_actions, n_codes]`` of the transition counts."""
        view = self._counts.view()
        view.setflags(write=False)
        return view

    @property
    def n_transitions(self) -> int:
        """How many transitions have been recorded."""
        return int(self._counts.sum())

    def action_counts(self) -> np.ndarray:
        """``int64[n_codes, n_actions]``: how often each action was taken from each code."""
        return self._counts.sum(axis=2)

    def transition_probs(self) -> np.ndarray:
        """``float64[n_codes, n_actions, n_codes]``: ``T(c' | c, a)``; zero rows where unseen."""
        return normalise_counts(self._counts)

    def visit_counts(self) -> np.ndarray:
        """``int64[n_codes]``: how often a recorded transition entered each code.

        Over one trajectory this is each code's number of occurrences, less one for the
        first code (entered by no recorded transition).
        """
        return self._counts.sum(axis=(0, 1))

    def seen_codes(self) -> np.ndarray:
        """Sorted ``int64`` ids of the codes in at least one transition (either end)."""
        seen = self._counts.sum(axis=(1, 2)) + self.visit_counts() > 0
        return np.flatnonzero(seen)

    def reachable_from(self, code: int) -> np.ndarray:
        """Sorted ``int64`` ids of the codes reachable from ``code`` (``code`` included)."""
        code = self.check_code(code, "code")
        order = csgraph.breadth_first_order(
            self.to_sparse_graph(), code, directed=True, return_predecessors=False
        )
        return np.sort(order).astype(np.int64)

    def check_code(self, code: Any, name: str = "code") -> int:
        """``code`` as an ``int``, or raise naming the valid range."""
        code = check_int(code, name)
        if not 0 <= code < self._n_codes:
            raise ValueError(
                f"{name}={code} is not a code of this model: use 0..{self._n_codes - 1}"
            )
        return int(code)

    # ------------------------------------------------------------ exports
    def to_sparse_graph(self) -> sparse.csr_array:
        """``csr_array[n_codes, n_codes]``: transition counts summed over actions.

        Entry ``(c, c')`` is how often any action led from ``c`` to ``c'``; it is stored
        only where positive, so :mod:`scipy.sparse.csgraph` sees exactly the observed edges.
        """
        return sparse.csr_array(self._counts.sum(axis=1))

    def to_networkx(self) -> nx.MultiDiGraph:
        """A ``networkx.MultiDiGraph``: one edge ``(c, c', key=a)`` per observed transition.

        Edges carry ``count`` and ``prob`` (``T(c' | c, a)``); nodes (the seen codes)
        carry ``visits`` (:meth:`visit_counts`).
        """
        try:
            import networkx as nx
        except ImportError as error:  # networkx is not a dependency of acstate
            raise ImportError(
                "LatentMDP.to_networkx needs networkx: pip install networkx "
                "(or use to_sparse_graph(), which needs only scipy)"
            ) from error
        probs, visits = self.transition_probs(), self.visit_counts()
        graph = nx.MultiDiGraph()
        graph.add_nodes_from((int(c), {"visits": int(visits[c])}) for c in self.seen_codes())
        source, action, target = np.nonzero(self._counts)
        graph.add_edges_from(
            (int(s), int(t), int(a), {"count": int(self._counts[s, a, t]), "prob": probs[s, a, t]})
            for s, a, t in zip(source, action, target, strict=True)
        )
        return graph

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The model as plain arrays (``np.savez(path, **mdp.to_arrays())``).

        Keys: ``counts``, ``transition_probs``, ``action_counts``, ``visit_counts``;
        :meth:`from_counts` rebuilds the model from ``counts`` alone.
        """
        return {
            "counts": self._counts.copy(),
            "transition_probs": self.transition_probs(),
            "action_counts": self.action_counts(),
            "visit_counts": self.visit_counts(),
        }

    # ------------------------------------------------------------ planning
    def value_iteration(
        self,
        rewards: np.ndarray,
        gamma: float = 0.99,
        terminal_probs: np.ndarray | None = None,
        tol: float = 1e-8,
        max_iter: int = 10_000,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Optimal values of the learned model: ``(values[n_codes], q_values[n_codes, n_actions])``.

        ``Q(c, a) = R(c, a) + gamma * (1 - p_end(c, a)) * sum_c' T(c' | c, a) V(c')`` with
        ``V(c) = max_a Q(c, a)``. Unseen pairs have no successors, so their value is
        their reward (0 for a reward table built from data).

        Args:
            rewards: ``R(c, a)``, mean reward of taking ``a`` in ``c``, ``[n_codes, n_actions]``.
            gamma: discount in ``[0, 1)``.
            terminal_probs: ``p_end(c, a)``, the chance that the episode ends after taking
                ``a`` in ``c`` (no bootstrapping then); ``None`` for never.
            tol: stop once no value changes by more than ``tol``.
            max_iter: stop after this many sweeps at most.

        Example:
            >>> import numpy as np
            >>> mdp = LatentMDP.from_codes(np.array([0, 1, 2]), np.array([0, 0]), 3, 1)
            >>> rewards = np.array([[0.0], [1.0], [0.0]])
            >>> values, q = mdp.value_iteration(rewards, gamma=0.5)
            >>> values.tolist()
            [0.5, 1.0, 0.0]
        """
        shape = (self._n_codes, self._n_actions)
        rewards = np.asarray(rewards, dtype=np.float64)
        if rewards.shape != shape:
            raise ValueError(
                f"rewards must have shape (n_codes, n_actions) = {shape}, got {rewards.shape}"
            )
        if not 0.0 <= gamma < 1.0:
            raise ValueError(
                f"gamma must be in [0, 1) so that value iteration converges, got {gamma}"
            )
        discount = np.full(shape, gamma)
        if terminal_probs is not None:
            terminal_probs = np.asarray(terminal_probs, dtype=np.float64)
            if terminal_probs.shape != shape:
                raise ValueError(
                    f"terminal_probs must have shape {shape}, got {terminal_probs.shape}"
                )
            discount *= 1.0 - terminal_probs
        probs = self.transition_probs()
        values = np.zeros(self._n_codes)
        q_values = rewards.copy()
        for _ in range(max_iter):
            q_values = rewards + discount * np.einsum("sat,t->sa", probs, values)
            new_values = q_values.max(axis=1)
            converged = np.abs(new_values - values).max() <= tol
            values = new_values
            if converged:
                break
        return values, q_values

    def __repr__(self) -> str:
        return (
            f"LatentMDP(n_codes={self._n_codes}, n_actions={self._n_actions}, "
            f"transitions={self.n_transitions}, seen_codes={len(self.seen_codes())})"
        )
