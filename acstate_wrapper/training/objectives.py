"""Training objectives: the AC-State multi-step inverse loss and the paper's baselines.

An objective takes the model and a batch of pairs ``(x_t, x_{t+k}, a_t, k)`` and returns
named loss terms: its main loss under its own name (``ObjectiveSpec.main_loss``:
``"inverse"``, ``"reconstruction"``, ``"forward"`` or ``"contrastive"``; the trainer
validates on it) and the bottleneck terms ``"kl"`` and ``"commitment"`` on both ends;
the trainer weighs the bottleneck terms and sums the rest. Every objective shares the
encoder and bottleneck, so in the paper's tables only the objective differs:

* ``acstate``: multi-step inverse model, ``-log P(a_t | f(x_t), f(x_{t+k}), k)``;
* ``one_step_inverse``: the same with ``k = 1`` only (merges states that look alike
  one step away, e.g. the arm's middle row);
* ``autoencoder``: reconstruct ``x_t`` from ``f(x_t)`` (squared error);
* ``forward``: predict ``x_{t+1}`` from ``f(x_t)`` and ``a_t`` (squared error);
* ``contrastive``: temporal InfoNCE, ``f(x_t)`` against ``f(x_{t+k})`` among the batch;
* ``simclr``: InfoNCE between two augmentations (shift, brightness) of ``x_t``;
* ``acdf``: the multi-step inverse loss plus a latent forward loss,
  ``-log P(f(x_{t+1}) | f(x_t), a_t)`` (Levine, Stone and Zhang, 2024): codes whose
  counted transitions are not deterministic cost extra, which the inverse loss alone
  does not see (:mod:`acstate_wrapper.exact_losses` has the tabular counterexamples).

Before quantization the tile-token encoder gives one vector per tile ``[B, n_tiles, D]``;
every loss is then computed per token and averaged with the selection gate's weights
(:func:`token_average`), as the inverse loss is.

Example:
    >>> sorted(OBJECTIVES)
    ['acdf', 'acstate', 'autoencoder', 'contrastive', 'forward', 'one_step_inverse', 'simclr']
    >>> get_objective("forward").head, get_objective("forward").max_k
    ('forward', 1)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F

from acstate_wrapper.nn.model import ACStateModel, Encoded


@dataclass
class PairBatch:
    """A training batch: observations at ``t`` and ``t+k``, the action at ``t`` and ``k``.

    ``prepared``: ``now`` and ``later`` are the encoder's prepared inputs
    (``model.encoder.prepared``), not raw observations; ``features``: they are the
    encoder's output (``model.encoder_output``, cached while the encoder is frozen).
    Both only for objectives that do not read raw observations
    (``ObjectiveSpec.reads_observations``).
    """

    now: torch.Tensor
    later: torch.Tensor
    actions: torch.Tensor
    k: torch.Tensor
    prepared: bool = False
    features: bool = False

    def encode(self, model: ACStateModel, inputs: torch.Tensor) -> Encoded:
        """``model.forward_encode`` of some of this batch's inputs, read as they are."""
        return model.forward_encode(inputs, self.prepared, self.features)


def encode_pair(model: ACStateModel, batch: PairBatch) -> tuple[Encoded, Encoded]:
    """Encode both ends of each pair in one pass through the encoder."""
    both = batch.encode(model, torch.cat([batch.now, batch.later]))
    half = len(batch.now)
    return both.rows(slice(0, half)), both.rows(slice(half, None))


def multi_step_inverse(model: ACStateModel, batch: PairBatch) -> dict[str, torch.Tensor]:
    """``-log P(a_t | f(x_t), f(x_{t+k}), k)`` (paper, equation 1)."""
    now, later = encode_pair(model, batch)
    logits = model.inverse_logits(now.quantized.vectors, later.quantized.vectors, batch.k)
    return {"inverse": inverse_nll(model, logits, batch.actions), **bottleneck_terms(now, later)}


def one_step_inverse(model: ACStateModel, batch: PairBatch) -> dict[str, torch.Tensor]:
    """``-log P(a_t | f(x_t), f(x_{t+1}))``: the multi-step loss at ``k = 1`` only."""
    _require_one_step(batch, "one_step_inverse")
    return multi_step_inverse(model, batch)


def autoencoder(model: ACStateModel, batch: PairBatch) -> dict[str, torch.Tensor]:
    """Squared error reconstructing both ends of each pair from their own codes."""
    now, later = encode_pair(model, batch)
    decoder = _head(model, "decoder")
    error = _squared_error(
        model,
        decoder(torch.cat([now.quantized.vectors, later.quantized.vectors])),
        decoder.target(torch.cat([batch.now, batch.later])),
    )
    return {"reconstruction": token_average(model, error), **bottleneck_terms(now, later)}


def forward_model(model: ACStateModel, batch: PairBatch) -> dict[str, torch.Tensor]:
    """Squared error predicting ``x_{t+1}`` from ``f(x_t)`` and ``a_t``."""
    _require_one_step(batch, "forward")
    now, later = encode_pair(model, batch)
    decoder = _head(model, "forward")
    error = _squared_error(
        model, decoder(now.quantized.vectors, batch.actions), decoder.target(batch.later)
    )
    return {"forward": token_average(model, error), **bottleneck_terms(now, later)}


def temporal_contrastive(model: ACStateModel, batch: PairBatch) -> dict[str, torch.Tensor]:
    """InfoNCE: ``f(x_{t+k})`` is the positive of ``f(x_t)``, the batch's others negatives."""
    now, later = encode_pair(model, batch)
    loss = info_nce(model, now.quantized.vectors, later.quantized.vectors)
    return {"contrastive": loss, **bottleneck_terms(now, later)}


def simclr(model: ACStateModel, batch: PairBatch) -> dict[str, torch.Tensor]:
    """InfoNCE between two random augmentations of each ``x_t`` (Chen et al., 2020)."""
    views = PairBatch(
        now=augment(batch.now, model.config.obs_low, model.config.obs_high),
        later=augment(batch.now, model.config.obs_low, model.config.obs_high),
        actions=batch.actions,
        k=batch.k,
    )
    return temporal_contrastive(model, views)


def acdf(model: ACStateModel, batch: PairBatch) -> dict[str, torch.Tensor]:
    """Multi-step inverse loss plus the latent forward loss on the batch's ``k = 1`` pairs.

    The trainer sums both terms; it validates (keeps the best checkpoint, stops early,
    watches for memorisation) on ``"inverse"`` as for AC-State: the forward term's scale
    changes when quantisation starts, so a sum would not compare across training.

    The forward loss is the cross-entropy of the next code under the head's distribution
    over the codebook (:meth:`LatentForwardHead.code_logits`), once quantising: before
    there are no codes, and the warm-up is AC-State's (a forward term on the continuous
    features there kept the inverse loss from falling on NineMaze in 200 steps, and an
    unweighted per-tile one kept the tile gate from settling on PeriodicCart). Both ends
    share the encoder and bottleneck; the gradient reaches the encoder through ``f(x_t)``
    only, so it shapes the codes when the encoder trains on (``finetune_lr > 0``).
    """
    now, later = encode_pair(model, batch)
    logits = model.inverse_logits(now.quantized.vectors, later.quantized.vectors, batch.k)
    inverse = inverse_nll(model, logits, batch.actions)
    forward = latent_forward_loss(model, now, later, batch)
    return {"inverse": inverse, "forward": forward, **bottleneck_terms(now, later)}


def latent_forward_loss(
    model: ACStateModel, now: Encoded, later: Encoded, batch: PairBatch
) -> torch.Tensor:
    """``-log P(f(x_{t+1}) | f(x_t), a_t)`` over the pairs with ``k = 1`` (0 if none)."""
    head = _head(model, "latent_forward")
    one = batch.k == 1
    quantizer = model.quantizer
    if not bool(one.any()) or not bool(quantizer.initialised):
        return now.kl.new_zeros(())
    predicted = head(now.quantized.vectors[one], batch.actions[one])
    if not hasattr(quantizer, "codebook"):
        raise ValueError(
            "the 'acdf' objective predicts codes over a VQ codebook; use "
            "BottleneckConfig(quantizer='vq')"
        )
    codes = later.quantized.codes[one]
    return F.cross_entropy(head.code_logits(predicted, quantizer.codebook), codes)


def bottleneck_terms(now: Encoded, later: Encoded) -> dict[str, torch.Tensor]:
    """The bottleneck's KL and commitment losses on both ends of each pair."""
    return {
        "kl": (now.kl + later.kl).mean(),
        "commitment": (now.quantized.commitment + later.quantized.commitment).mean(),
    }


def token_average(model: ACStateModel, per_row: torch.Tensor) -> torch.Tensor:
    """Mean of a per-row loss ``[B]``, or of a per-token one ``[B, n_tiles]`` weighted by
    the token-selection gate (each token's loss is its own tile's)."""
    if not model.per_token:
        return per_row.mean()
    return (per_row.mean(0) * model.encoder.token_weights()).sum()


CONTRASTIVE_TEMPERATURE = 0.1


def info_nce(model: ACStateModel, first: torch.Tensor, second: torch.Tensor) -> torch.Tensor:
    """Symmetric InfoNCE of projected, normalised vectors; row ``i`` of each is a positive
    pair, every other row of the batch a negative. Per-token vectors: one loss per token."""
    project = _head(model, "projection")
    a = F.normalize(project(first), dim=-1)
    b = F.normalize(project(second), dim=-1)
    if not model.per_token:
        a, b = a.unsqueeze(1), b.unsqueeze(1)
    logits = torch.einsum("bnd,cnd->nbc", a, b) / CONTRASTIVE_TEMPERATURE  # [n, B, B]
    n_tokens, rows = logits.shape[:2]
    targets = torch.arange(rows, device=logits.device).repeat(n_tokens)
    per_row = 0.5 * (
        F.cross_entropy(logits.reshape(-1, rows), targets, reduction="none")
        + F.cross_entropy(logits.transpose(1, 2).reshape(-1, rows), targets, reduction="none")
    )
    per_row = per_row.reshape(n_tokens, rows).T  # [B, n]
    return token_average(model, per_row if model.per_token else per_row[:, 0])


AUGMENT_SHIFT = 4
"""SimCLR: the largest random translation, in elements of the first two axes."""
AUGMENT_BRIGHTNESS = 0.2
"""SimCLR: the largest random change of contrast and of brightness, as a fraction."""


def augment(obs: torch.Tensor, low: float, high: float) -> torch.Tensor:
    """Randomly translated (edges replicated) and brightness-jittered float copies.

    Works on images ``[B, H, W, C]`` and grids ``[B, H, W]``; vectors cannot be shifted.
    """
    if obs.dim() < 3:
        raise ValueError(
            f"simclr augments images or grids (B, H, W[, C]), got observations of shape "
            f"{tuple(obs.shape[1:])}; use the 'contrastive' objective for vectors"
        )
    batch, height, width = obs.shape[:3]
    shift = torch.randint(-AUGMENT_SHIFT, AUGMENT_SHIFT + 1, (2, batch, 1)).to(obs.device)
    rows = (torch.arange(height, device=obs.device) + shift[0]).clamp(0, height - 1)
    cols = (torch.arange(width, device=obs.device) + shift[1]).clamp(0, width - 1)
    picked = torch.arange(batch, device=obs.device)[:, None, None]
    x = obs.float()[picked, rows[:, :, None], cols[:, None, :]]
    jitter = (torch.rand(2, batch) * 2 - 1).to(obs.device) * AUGMENT_BRIGHTNESS
    view = (batch,) + (1,) * (obs.dim() - 1)
    x = x * (1 + jitter[0].view(view)) + jitter[1].view(view) * (high - low)
    return x.clamp(low, high)


def _squared_error(
    model: ACStateModel, prediction: torch.Tensor, target: torch.Tensor
) -> torch.Tensor:
    """``[B]`` (or ``[B, n_tiles]`` for per-token predictions) mean squared error."""
    if model.per_token:
        target = target.unsqueeze(1)
    return (prediction - target).pow(2).mean(-1)


def _head(model: ACStateModel, kind: str) -> torch.nn.Module:
    if model.config.head != kind:
        raise ValueError(
            f"this objective needs a model built with ModelConfig(head={kind!r}), got "
            f"head={model.config.head!r}; acstate_wrapper.training.train builds it"
        )
    assert model.head is not None
    return model.head


def _require_one_step(batch: PairBatch, name: str) -> None:
    if bool((batch.k != 1).any()):
        raise ValueError(
            f"the {name!r} objective trains on one-step pairs only; set TrainConfig(max_k=1) "
            "(acstate_wrapper.training.train does)"
        )


def inverse_nll(model: ACStateModel, logits: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """Mean negative log-likelihood of the actions.

    Per-token logits ``[B, n_tiles, A]``: each token predicts on its own, and the loss
    is the selection gate's weighted average of the per-token losses, so every token's
    predictor stays an honest model of its own tile (the trainer moves the gate).
    """
    if not model.per_token:
        return F.cross_entropy(logits, actions)
    return (per_token_nll(logits, actions) * model.encoder.token_weights()).sum()


def per_token_nll(logits: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """``[n_tiles]`` mean negative log-likelihood of each token's own prediction."""
    n_tokens = logits.shape[1]
    return (
        F.cross_entropy(
            logits.reshape(-1, logits.shape[-1]),
            actions.repeat_interleave(n_tokens),
            reduction="none",
        )
        .reshape(-1, n_tokens)
        .mean(0)
    )


Objective = Callable[[ACStateModel, PairBatch], dict[str, torch.Tensor]]


@dataclass(frozen=True)
class ObjectiveSpec:
    """A registered objective: its loss, the head it needs and the horizon it allows.

    Calling the spec computes the loss, so the trainer treats it as an :data:`Objective`.

    Attributes:
        loss: ``loss(model, batch) -> terms``.
        summary: one line for ``--help`` and tables.
        head: the :data:`~acstate_wrapper.nn.heads.HEAD_KINDS` entry the model needs, or None.
        max_k: the largest horizon the loss accepts (None: any).
        label: the method's name in the paper's tables.
        reads_observations: the loss reads raw observations (reconstruction targets,
            augmentations), so its batches cannot carry prepared encoder inputs.
        main_loss: the name of the term that validation and early stopping follow.
    """

    loss: Objective = field(repr=False)
    summary: str
    head: str | None = None
    max_k: int | None = None
    label: str = ""
    reads_observations: bool = False
    main_loss: str = "inverse"

    def __call__(self, model: ACStateModel, batch: PairBatch) -> dict[str, torch.Tensor]:
        return self.loss(model, batch)


OBJECTIVES: dict[str, ObjectiveSpec] = {
    "acstate": ObjectiveSpec(
        multi_step_inverse, "multi-step inverse model (AC-State)", label="AC-State"
    ),
    "one_step_inverse": ObjectiveSpec(
        one_step_inverse, "one-step inverse model", max_k=1, label="1-Step Inverse"
    ),
    "autoencoder": ObjectiveSpec(
        autoencoder,
        "reconstruct x_t from its code",
        head="decoder",
        label="Autoencoder",
        reads_observations=True,
        main_loss="reconstruction",
    ),
    "forward": ObjectiveSpec(
        forward_model,
        "predict x_{t+1} from the code and action",
        head="forward",
        max_k=1,
        label="Forward Generative",
        reads_observations=True,
        main_loss="forward",
    ),
    "contrastive": ObjectiveSpec(
        temporal_contrastive,
        "temporal InfoNCE between x_t and x_{t+k}",
        head="projection",
        label="Contrastive",
        main_loss="contrastive",
    ),
    "simclr": ObjectiveSpec(
        simclr,
        "InfoNCE between two augmentations of x_t",
        head="projection",
        label="SimCLR",
        reads_observations=True,
        main_loss="contrastive",
    ),
    "acdf": ObjectiveSpec(
        acdf,
        "multi-step inverse plus latent forward model (ACDF)",
        head="latent_forward",
        label="ACDF",
    ),
}
"""Objectives by name, selectable in :class:`~acstate_wrapper.training.TrainConfig`."""


def get_objective(name: str) -> ObjectiveSpec:
    """The registered objective ``name``; unknown names list the valid ones."""
    if name not in OBJECTIVES:
        raise ValueError(f"unknown objective {name!r}; choose one of {sorted(OBJECTIVES)}")
    return OBJECTIVES[name]
