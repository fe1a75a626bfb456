"""Objective heads of the baselines: observation decoders and a contrastive projection.

AC-State needs only its inverse head (in :mod:`acstate_wrapper.nn.model`). The baselines
of the paper's tables put another head on the *same* encoder and bottleneck:

* ``"decoder"``: the autoencoder reconstructs the observation from its code;
* ``"forward"``: the forward generative model predicts the next observation from the
  code and the action;
* ``"projection"``: the contrastive models compare projected codes (InfoNCE);
* ``"latent_forward"``: ACDF's latent forward model predicts the next code's vector from
  the code and the action (:class:`LatentForwardHead`).

A model builds the head its :class:`~acstate_wrapper.nn.model.ModelConfig` names, so the
head's weights are ordinary submodule parameters: the optimiser sees them and
checkpoints save and reload them. Decoders predict a :class:`ReconstructionTarget`, the
observation scaled to [0, 1] and average-pooled to a few pixels a side, which keeps
them small enough for a CPU.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from acstate_wrapper.nn.encoders import ImageLayout, image_layout

HEAD_KINDS = ("decoder", "forward", "projection", "latent_forward")

TARGET_SIDE = 16
"""Images are average-pooled until their height is at most this many pixels."""

PROJECTION_DIM = 32


class ReconstructionTarget(nn.Module):
    """Raw observations -> ``float32[B, size]``: scaled to [0, 1], images pooled.

    2-D grids and vectors are kept at full resolution (they are small); 3-D images (either
    :func:`~acstate_wrapper.nn.encoders.image_layout`) are average-pooled by
    ``ceil(H / TARGET_SIDE)``.
    """

    def __init__(self, obs_shape: tuple[int, ...], low: float, high: float) -> None:
        super().__init__()
        self.layout = image_layout(obs_shape) if len(obs_shape) == 3 else None
        self.pool = target_pool(self.layout)
        self.low, self.scale = float(low), 1.0 / (high - low) if high > low else 1.0
        with torch.no_grad():
            self.size = self(torch.zeros(1, *obs_shape)).shape[1]

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = (obs.float() - self.low) * self.scale
        if self.layout is not None:
            x = self.layout.nchw(x)
            if self.pool > 1:
                x = F.avg_pool2d(x, self.pool, ceil_mode=True)
        return x.flatten(1)


def target_pool(layout: ImageLayout | None) -> int:
    """The pooling of :class:`ReconstructionTarget` for a 3-D image's ``layout`` (1: none)."""
    return 1 if layout is None else max(1, -(-layout.height // TARGET_SIDE))


def _mlp(in_dim: int, hidden: int, out_dim: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(in_dim, hidden),
        nn.ReLU(),
        nn.Linear(hidden, hidden),
        nn.ReLU(),
        nn.Linear(hidden, out_dim),
    )


class ObservationDecoder(nn.Module):
    """Code vector (plus, for a forward model, the one-hot action) -> reconstruction target.

    Per-token vectors ``[B, n_tiles, D]`` give per-token predictions ``[B, n_tiles, size]``.
    """

    def __init__(
        self,
        latent_dim: int,
        hidden: int,
        target: ReconstructionTarget,
        n_actions: int = 0,
    ) -> None:
        super().__init__()
        self.target = target
        self.n_actions = n_actions
        self.net = _mlp(latent_dim + n_actions, hidden, target.size)

    def forward(self, vectors: torch.Tensor, actions: torch.Tensor | None = None) -> torch.Tensor:
        if self.n_actions:
            if actions is None:
                raise ValueError("a forward decoder predicts from the code *and* the action")
            one_hot = F.one_hot(actions, self.n_actions).to(vectors.dtype)
            tokens = (1,) * (vectors.dim() - 2)  # per-token vectors share the row's action
            one_hot = one_hot.view(len(actions), *tokens, -1).expand(*vectors.shape[:-1], -1)
            vectors = torch.cat([vectors, one_hot], dim=-1)
        return self.net(vectors)


class LatentForwardHead(nn.Module):
    """ACDF's latent forward model: ``(code vector, action) -> predicted next code vector``.

    :meth:`code_logits` turns the prediction into a distribution over a codebook: the
    logit of each code is minus its squared distance to the prediction, times a learned
    sharpness, so a deterministic latent model can reach a loss near 0.

    Example:
        >>> head = LatentForwardHead(latent_dim=4, n_actions=2, hidden=8)
        >>> head(torch.zeros(3, 4), torch.tensor([0, 1, 1])).shape
        torch.Size([3, 4])
    """

    def __init__(self, latent_dim: int, n_actions: int, hidden: int) -> None:
        super().__init__()
        self.n_actions = n_actions
        self.net = _mlp(latent_dim + n_actions, hidden, latent_dim)
        self.log_sharpness = nn.Parameter(torch.zeros(()))

    def forward(self, vectors: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        one_hot = F.one_hot(actions, self.n_actions).to(vectors.dtype)
        return self.net(torch.cat([vectors, one_hot], dim=-1))

    def code_logits(self, predicted: torch.Tensor, codebook: torch.Tensor) -> torch.Tensor:
        """``[B, n_codes]`` logits of the next code from predictions ``[B, D]``."""
        return -torch.cdist(predicted, codebook).pow(2) * self.log_sharpness.exp()


def build_head(
    kind: str | None,
    obs_shape: tuple[int, ...],
    low: float,
    high: float,
    latent_dim: int,
    n_actions: int,
    hidden: int,
) -> nn.Module | None:
    """The head ``kind`` names (None: no head, as for AC-State itself)."""
    if kind is None:
        return None
    if kind not in HEAD_KINDS:
        raise ValueError(f"unknown head {kind!r}; choose None or one of {HEAD_KINDS}")
    if kind == "projection":
        return _mlp(latent_dim, hidden, PROJECTION_DIM)
    if kind == "latent_forward":
        return LatentForwardHead(latent_dim, n_actions, hidden)
    target = ReconstructionTarget(obs_shape, low, high)
    return ObservationDecoder(
        latent_dim, hidden, target, n_actions=n_actions if kind == "forward" else 0
    )
