"""The AC-State model: encoder -> Gaussian bottleneck -> quantizer, and the inverse head.

``f(x)`` is the discrete code; the multi-step inverse head predicts the first action
``a_t`` from ``(f(x_t), f(x_{t+k}), k)``. A baseline objective's own head (decoder,
forward model, contrastive projection; see :mod:`acstate_wrapper.nn.heads`) is built from
``ModelConfig.head``. Only torch is imported here: the model knows nothing of
environments or Stable-Baselines3.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import torch
from torch import nn

from acstate_wrapper.nn.bottleneck import (
    BottleneckConfig,
    GaussianBottleneck,
    Quantized,
    build_quantizer,
)
from acstate_wrapper.nn.encoders import EncoderConfig, TileTokenEncoder, build_encoder
from acstate_wrapper.nn.heads import build_head


@dataclass(frozen=True)
class ModelConfig:
    """Everything needed to rebuild a model: observation format, actions, architecture.

    ``head`` names a baseline objective's extra head (one of
    :data:`acstate_wrapper.nn.heads.HEAD_KINDS`), or None for AC-State's inverse head alone.
    """

    obs_shape: tuple[int, ...]
    obs_dtype: str
    obs_low: float
    obs_high: float
    n_actions: int
    max_k: int
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    bottleneck: BottleneckConfig = field(default_factory=BottleneckConfig)
    head_hidden: int = 256
    k_embedding: int = 32
    head: str | None = None


@dataclass
class Encoded:
    """One encoding pass: quantized vectors, codes and the per-row bottleneck losses."""

    quantized: Quantized
    kl: torch.Tensor
    log_var: torch.Tensor

    def rows(self, index: slice) -> Encoded:
        """The same pass restricted to some rows of the batch."""
        q = self.quantized
        return Encoded(
            Quantized(q.vectors[index], q.codes[index], q.commitment[index]),
            self.kl[index],
            self.log_var[index],
        )


class ACStateModel(nn.Module):
    """Encoder, bottleneck, multi-step inverse head and the objective's head, if any.

    Example:
        >>> config = ModelConfig(obs_shape=(4,), obs_dtype="float32", obs_low=0.0,
        ...                      obs_high=1.0, n_actions=3, max_k=5)
        >>> model = ACStateModel(config).eval()
        >>> model.encode(np.zeros((2, 4), dtype=np.float32)).shape
        (2,)
    """

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        self.encoder = build_encoder(
            config.obs_shape, config.obs_low, config.obs_high, config.encoder
        )
        self.gaussian = GaussianBottleneck(config.encoder.out_dim, config.bottleneck.latent_dim)
        self.quantizer = build_quantizer(config.bottleneck)
        self.k_embed = nn.Embedding(config.max_k + 1, config.k_embedding)
        latent = config.bottleneck.latent_dim
        self.inverse_head = nn.Sequential(
            nn.Linear(2 * latent + config.k_embedding, config.head_hidden),
            nn.ReLU(),
            nn.Linear(config.head_hidden, config.head_hidden),
            nn.ReLU(),
            nn.Linear(config.head_hidden, config.n_actions),
        )
        self.head = build_head(
            config.head,
            config.obs_shape,
            config.obs_low,
            config.obs_high,
            latent,
            config.n_actions,
            config.head_hidden,
        )

    @property
    def n_codes(self) -> int:
        return self.config.bottleneck.num_codes

    def resize_codebook(self, n_codes: int) -> None:
        """A fresh, empty VQ codebook of ``n_codes`` (the trainer grows it to fit the data;
        the config follows, so a checkpoint rebuilds the same size)."""
        bottleneck = replace(self.config.bottleneck, n_codes=n_codes)
        self.config = replace(self.config, bottleneck=bottleneck)
        self.quantizer = build_quantizer(bottleneck).to(self.device)

    @property
    def tokenised(self) -> bool:
        """Whether the encoder yields one feature vector per tile (see TileTokenEncoder)."""
        return isinstance(self.encoder, TileTokenEncoder)

    @property
    def device(self) -> torch.device:
        """Where the model's parameters live (inputs are moved there)."""
        return self.inverse_head[0].weight.device

    @property
    def per_token(self) -> bool:
        """Whether encoding yields one vector per tile, ``[B, n_tiles, D]`` (a tile-token
        encoder before quantization, while the selection gate is still moving), rather
        than one pooled vector per observation, ``[B, D]``. Every loss reads this flag."""
        return self.tokenised and not bool(self.quantizer.initialised)

    def code_columns(self) -> slice | None:
        """The observation columns (axis 2) a code depends on; None: the whole observation."""
        return self.encoder.code_columns() if self.tokenised else None

    def _encoder_features(
        self, obs: torch.Tensor, from_prepared: bool, one_token: bool
    ) -> torch.Tensor:
        if self.tokenised and one_token:
            # only the selected tile's token carries the code
            only = self.encoder.selected_token()
            return self.encoder(obs, only=only, from_prepared=from_prepared)
        return self.encoder(obs, from_prepared=from_prepared)

    def encoder_output(self, obs: torch.Tensor, from_prepared: bool = False) -> torch.Tensor:
        """What the encoder hands the bottleneck (the selected tile's, for tile tokens)."""
        return self._encoder_features(obs, from_prepared, one_token=True)

    def features(self, obs: torch.Tensor, from_prepared: bool = False) -> torch.Tensor:
        """The Gaussian means before quantization (what the codebook clusters).

        ``from_prepared``: ``obs`` went through ``encoder.prepared`` already.
        """
        return self.gaussian(self.encoder_output(obs, from_prepared))[0]

    def forward_encode(
        self, obs: torch.Tensor, from_prepared: bool = False, from_features: bool = False
    ) -> Encoded:
        """Codes and bottleneck terms; ``[B, n_tiles, ...]`` for tokens before quantizing.

        ``from_prepared``: ``obs`` went through ``encoder.prepared`` already;
        ``from_features``: ``obs`` is the encoder's output already (:meth:`encoder_output`;
        the trainer caches it once the encoder is frozen).
        """
        if from_features:
            h = obs
        else:
            h = self._encoder_features(obs, from_prepared, one_token=not self.per_token)
        mu, log_var, kl = self.gaussian(h)
        quantized = self.quantizer(mu)
        quantized.vectors = self.gaussian.noisy(quantized.vectors, log_var)
        return Encoded(quantized, kl, log_var)

    def inverse_logits(
        self, now: torch.Tensor, later: torch.Tensor, k: torch.Tensor
    ) -> torch.Tensor:
        """Action logits from the quantized vectors of ``x_t`` and ``x_{t+k}``.

        Per-token vectors ``[B, n_tiles, D]`` give per-token logits ``[B, n_tiles, A]``.
        """
        k_vec = self.k_embed(k)
        if self.per_token:
            k_vec = k_vec.unsqueeze(1).expand(-1, now.shape[1], -1)
        return self.inverse_head(torch.cat([now, later, k_vec], dim=-1))

    @torch.no_grad()
    def encode(self, observations: np.ndarray, batch_size: int = 1024) -> np.ndarray:
        """``int64[B]`` codes of a batch of raw observations (deterministic, no noise)."""
        observations = np.asarray(observations)
        if observations.shape[1:] != self.config.obs_shape:
            raise ValueError(
                f"observations must have shape (B, {', '.join(map(str, self.config.obs_shape))})"
                f" as the encoder was trained on, got {observations.shape}"
            )
        was_training = self.training
        self.eval()
        codes = [
            self.forward_encode(
                torch.from_numpy(observations[i : i + batch_size]).to(self.device)
            ).quantized.codes.cpu()
            for i in range(0, len(observations), batch_size)
        ]
        self.train(was_training)
        return torch.cat(codes).numpy().astype(np.int64) if codes else np.zeros(0, np.int64)
