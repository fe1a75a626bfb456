"""Observation encoders: MLP, CNN and a tile-token mixer for side-by-side observations.

Every encoder maps a batch of raw observations (any numeric dtype; scaled to [0, 1]
with the observation space's bounds, then standardised per element) to
``float32[B, out_dim]`` features that the bottleneck then turns into a discrete code.
:func:`default_encoder_kind` picks one from the observation shape:

* 1-D vectors (or anything else that is not 2-D/3-D), and 2-D grids and images smaller
  than :data:`MIN_IMAGE_SIDE` a side -> ``"mlp"``;
* 2-D grids or channels-last images made of several square tiles side by side (width a
  multiple of the height) -> ``"tiles"``: one token per tile, the prior that lets
  AC-State pick out the controlled maze among exogenous ones cheaply. The shape cannot
  tell such a row from one wide picture that the agent crosses, so the trainer keeps
  the tiles only where the action acts in one of them
  (:mod:`acstate_wrapper.training.encoder_choice`) and otherwise reads the frame whole
  (:func:`whole_frame_kind`);
* other images -> ``"cnn"``: ``(H, W, C)`` frames (Gymnasium's renders), ``(C, H, W)``
  (PyTorch's layout, and a stack of grey frames such as ``FrameStackObservation``'s) and
  larger ``(H, W)`` grey images, read as :func:`image_layout` says. Grey frames went to
  the MLP before: on grey 48x48 FrozenLakeOverlay frames the CNN holds 100.00% and
  99.77% held out at 0.18% and 2.15% DDE (seeds 0, 1), the MLP 99.17% and 98.77% at 9.63%
  and 11.96% (``benchmarks/results/NOTES.md``, session 19).

Why a plain CNN for noise that overlaps the agent: with translucent squares over a
FrozenLake frame (``ExoEnvs/FrozenLakeOverlay-v0``, 20,000 samples, seed 0) it was
measured against two coordinate channels (CoordConv), spatial-softmax keypoints and a
whitened nearest-mean code assignment, and none did better held out (98.1%, 98.0% and
98.4% against 98.5%; the keypoints took six times as long). Every one is right on the
training block; what is left is generalisation to unseen arrangements of the noise
(``benchmarks/results/NOTES.md``, "Encoders for noise over the agent").

Why images too are standardised per pixel, not per colour channel (which would keep
the gain a CNN's shared filters see the same everywhere): one gain per channel at the
narrow restart was measured (NOTES, session 17). Its features generalised better on
MiniGridEmpty8x8Overlay (a held-out frame's nearest training frame had its state for 87%
of frames against 74%, seed 0) and all 5 seeds left chance (62.1% mean held out against
48.3%), but seed 0 of MiniGridEmpty8x8Panel and of MiniGridEmpty8x8Shift then stayed
at chance, where a gain per pixel leaves it (74.1% and 46.4%), and Shift's seed 1 fell
from 56.9% to 46.7%: the per-pixel gains give the narrow phase its first gradient.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

ENCODER_KINDS = ("mlp", "cnn", "tiles")


GATE_TEMPERATURE = 0.02
"""Nats: a tile whose held-out loss is 0.1 below another's gets ~150x its weight."""


@dataclass(frozen=True)
class EncoderConfig:
    """Architecture of the encoder.

    Attributes:
        kind: ``"auto"`` (from the observation shape) or one of ``ENCODER_KINDS``.
        hidden: width of hidden layers.
        out_dim: feature size handed to the bottleneck.
        tile_width: width of one tile for ``"tiles"``; None means the observation height.
        token_pool: tiles of images are average-pooled to at most this many pixels a side.
        token_dim: width of each tile token in ``"tiles"`` (kept small: there are
            ``batch * n_tiles`` tokens).
        mixer_depth: number of gated mixer blocks in ``"tiles"``.
        token_mixing: whether the mixer blocks also mix across tiles (gated, starting
            nearly shut) or only within each tile.
        cnn_input: images larger than this are average-pooled to it before the CNN.
        cnn_channels: output channels of the CNN's four convolutions.
    """

    kind: str = "auto"
    hidden: int = 256
    out_dim: int = 64
    tile_width: int | None = None
    token_pool: int = 16
    token_dim: int = 64
    mixer_depth: int = 2
    token_mixing: bool = False
    cnn_input: int = 32
    cnn_channels: tuple[int, int, int, int] = (16, 32, 64, 64)


MIN_IMAGE_SIDE = 16
"""A 2-D or 3-D observation at least this many elements a side (and not a row of tiles)
is an image for the CNN; a smaller grid or image is read whole by the MLP."""


@dataclass(frozen=True)
class ImageLayout:
    """Where an image observation keeps its height, width and channels."""

    height: int
    width: int
    channels: int
    channels_first: bool

    def nchw(self, x: torch.Tensor) -> torch.Tensor:
        """A batch of such observations as ``[B, C, H, W]``."""
        if x.dim() == 3:  # (B, H, W) grey
            return x.unsqueeze(1)
        return x if self.channels_first else x.permute(0, 3, 1, 2)

    def cnn_pool(self, cnn_input: int) -> int:
        """The average pooling that brings the shorter side down to about ``cnn_input``
        (square frames: both). By the longer side, a flat frame would lose its height:
        HouseNav's 32x384 panorama (``obs_layout="tiled"``) would be 2x32, too small for
        the convolutions."""
        return max(1, min(self.height, self.width) // cnn_input)

    def pooled_size_bound(self, pool: int) -> int:
        """At least the elements of one such image pooled by ``pool`` (either rounding)."""
        return self.channels * (self.height // pool + 1) * (self.width // pool + 1)


def image_layout(obs_shape: tuple[int, ...]) -> ImageLayout | None:
    """How observations of ``obs_shape`` read as images; None unless 2-D or 3-D.

    A 3-D shape is channels first when its first axis is strictly its shortest (how SB3
    tells ``(C, H, W)`` from ``(H, W, C)``): ``(4, 84, 84)`` is four grey frames, ``(48,
    48, 3)`` and ``(80, 720, 3)`` are RGB frames.

    Example:
        >>> image_layout((4, 84, 84)), image_layout((17,))
        (ImageLayout(height=84, width=84, channels=4, channels_first=True), None)
    """
    if len(obs_shape) == 2:
        return ImageLayout(obs_shape[0], obs_shape[1], 1, False)
    if len(obs_shape) != 3:
        return None
    if obs_shape[0] < min(obs_shape[1], obs_shape[2]):
        return ImageLayout(obs_shape[1], obs_shape[2], obs_shape[0], True)
    return ImageLayout(obs_shape[0], obs_shape[1], obs_shape[2], False)


def default_encoder_kind(obs_shape: tuple[int, ...]) -> str:
    """The encoder kind that suits observations of ``obs_shape`` (see module docstring);
    where the shape could be a row of tiles, the trainer asks the data too
    (:mod:`acstate_wrapper.training.encoder_choice`)."""
    return "tiles" if may_be_tiles(obs_shape) else whole_frame_kind(obs_shape)


def may_be_tiles(obs_shape: tuple[int, ...]) -> bool:
    """Whether ``obs_shape`` is a grid or channels-last image at least two square tiles
    wide (its width a multiple of its height)."""
    layout = image_layout(obs_shape)
    if layout is None or layout.channels_first:
        return False
    height, width = layout.height, layout.width
    return height > 0 and width % height == 0 and width // height > 1


def whole_frame_kind(obs_shape: tuple[int, ...]) -> str:
    """The encoder for observations of ``obs_shape`` read whole: ``"mlp"`` for vectors and
    for grids and images less than :data:`MIN_IMAGE_SIDE` a side (the CNN's four strided
    convolutions need 8 pixels a side), ``"cnn"`` for other images."""
    layout = image_layout(obs_shape)
    if layout is None or min(layout.height, layout.width) < MIN_IMAGE_SIDE:
        return "mlp"
    return "cnn"


def encoder_kind(obs_shape: tuple[int, ...], config: EncoderConfig) -> str:
    """The kind of encoder ``config`` builds for ``obs_shape`` (``"auto"`` resolved)."""
    return default_encoder_kind(obs_shape) if config.kind == "auto" else config.kind


def build_encoder(
    obs_shape: tuple[int, ...], low: float, high: float, config: EncoderConfig
) -> nn.Module:
    """Make the encoder that ``config`` names for observations of ``obs_shape``."""
    kind = encoder_kind(obs_shape, config)
    if kind not in ENCODER_KINDS:
        raise ValueError(f"unknown encoder kind {kind!r}; use 'auto' or one of {ENCODER_KINDS}")
    if kind == "tiles" and len(obs_shape) not in (2, 3):
        raise ValueError(f"the tiles encoder needs (H, W) or (H, W, C) input, got {obs_shape}")
    builder = {"mlp": MLPEncoder, "cnn": CNNEncoder, "tiles": TileTokenEncoder}[kind]
    return builder(obs_shape, low, high, config)


STD_FLOOR = 0.05
"""Added to each element's standard deviation (in [0, 1] units) when standardising, so
elements that never changed in the data stay bounded when they do."""


class _Scaled(nn.Module):
    """Base: scales raw observations to [0, 1] with the space bounds, then standardises
    each element with statistics of the training data (:meth:`fit_statistics`).

    Standardising matters: in a maze grid or frame almost every element is a constant
    wall or floor, and the agent is one element among hundreds; scaled only to [0, 1],
    its change is too small against the bottleneck's noise for the inverse loss to
    find it (training sits at ``log(n_actions)``). Standardised, the rare elements
    that move stand out. Until fitted, the mean is 0 and the spread 1.
    """

    def __init__(self, obs_shape: tuple[int, ...], low: float, high: float) -> None:
        super().__init__()
        self.obs_shape = tuple(obs_shape)
        scale = 1.0 / (high - low) if high > low else 1.0
        self.register_buffer("low", torch.tensor(float(low)), persistent=False)
        self.register_buffer("scale", torch.tensor(float(scale)), persistent=False)

    def _statistics_for(self, input_shape: tuple[int, ...]) -> None:
        """Create the mean and spread buffers for inputs of ``input_shape`` (per element)."""
        self.register_buffer("mean", torch.zeros(input_shape))
        self.register_buffer("inv_std", torch.ones(input_shape))

    def scaled(self, obs: torch.Tensor) -> torch.Tensor:
        """Raw observations as float in [0, 1]."""
        return (obs.float() - self.low) * self.scale

    def prepared(self, obs: torch.Tensor) -> torch.Tensor:
        """What the network reads, before standardising (subclasses pool or reshape)."""
        return self.scaled(obs)

    @torch.no_grad()
    def fit_statistics(self, obs: torch.Tensor, from_prepared: bool = False) -> None:
        """Set the per-element mean and spread from a sample of raw observations (or of
        :meth:`prepared`'s output, with ``from_prepared``)."""
        x = obs if from_prepared else self.prepared(obs)
        self.mean.copy_(x.mean(0))
        self.inv_std.copy_(1.0 / (x.std(0, unbiased=False) + STD_FLOOR))

    @torch.no_grad()
    def weigh_inputs(self, weights: torch.Tensor) -> None:
        """Scale each standardised element by ``weights`` (shape of one prepared input):
        the encoder then starts out reading the heavy elements (see
        :mod:`acstate_wrapper.training.action_dependence`). Kept in ``inv_std``, so
        checkpoints carry it."""
        self.inv_std.mul_(weights.to(self.inv_std))

    def standardised(self, obs: torch.Tensor, from_prepared: bool = False) -> torch.Tensor:
        """Standardised network input; ``from_prepared``: ``obs`` is :meth:`prepared`'s
        output already (the trainer prepares a trajectory once, see training.py)."""
        return ((obs if from_prepared else self.prepared(obs)) - self.mean) * self.inv_std


class MLPEncoder(_Scaled):
    """Flatten, then a two-layer MLP."""

    def __init__(self, obs_shape: tuple[int, ...], low: float, high: float, config: EncoderConfig):
        super().__init__(obs_shape, low, high)
        size = int(torch.tensor(obs_shape).prod())
        self._statistics_for((size,))
        self.net = nn.Sequential(
            nn.Linear(size, config.hidden),
            nn.ReLU(),
            nn.Linear(config.hidden, config.hidden),
            nn.ReLU(),
            nn.Linear(config.hidden, config.out_dim),
        )

    def prepared(self, obs: torch.Tensor) -> torch.Tensor:
        return self.scaled(obs).flatten(1)

    def forward(self, obs: torch.Tensor, from_prepared: bool = False) -> torch.Tensor:
        return self.net(self.standardised(obs, from_prepared))


class CNNEncoder(_Scaled):
    """A small strided CNN for images (any :func:`image_layout`), pooled to ``cnn_input``
    pixels first."""

    def __init__(self, obs_shape: tuple[int, ...], low: float, high: float, config: EncoderConfig):
        super().__init__(obs_shape, low, high)
        layout = image_layout(obs_shape)
        if layout is None:
            raise ValueError(f"the cnn encoder needs 2-D or 3-D images, got shape {obs_shape}")
        self.layout = layout
        height, width, channels = layout.height, layout.width, layout.channels
        self.pool = layout.cnn_pool(config.cnn_input)
        c1, c2, c3, c4 = config.cnn_channels
        self.conv = nn.Sequential(
            nn.Conv2d(channels, c1, 4, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(c1, c2, 4, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(c2, c3, 4, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(c3, c4, 3, stride=2, padding=1),
            nn.ReLU(),
        )
        input_shape = (channels, height // self.pool, width // self.pool)
        self._statistics_for(input_shape)
        with torch.no_grad():
            size = self.conv(torch.zeros(1, *input_shape))
        self.head = nn.Sequential(
            nn.Linear(size.numel(), config.hidden),
            nn.ReLU(),
            nn.Linear(config.hidden, config.out_dim),
        )

    def prepared(self, obs: torch.Tensor) -> torch.Tensor:
        """``[B, C, H', W']``: channels first, pooled (standardised after pooling: cheaper)."""
        x = self.layout.nchw(self.scaled(obs))
        return F.avg_pool2d(x, self.pool) if self.pool > 1 else x

    def forward(self, obs: torch.Tensor, from_prepared: bool = False) -> torch.Tensor:
        return self.head(self.conv(self.standardised(obs, from_prepared)).flatten(1))


MIN_TOKEN_WEIGHT = 1e-6
"""Selection-gate weights below this count as 0. A sharp gate gives the other tiles
weights near 1e-30, and the gradients they scale in the backward pass become denormal
floats, on which CPUs are 20 times slower (measured: NineMaze pixels training went
from 0.09 to 1.8 s a step once the gate had settled)."""


class GatedResidual(nn.Module):
    """``x + sigmoid(g(x)) * f(x)``: a residual update the network can switch off per unit."""

    def __init__(self, body: nn.Module, dim: int, gate_bias: float = 0.0) -> None:
        super().__init__()
        self.body = body
        self.gate = nn.Linear(dim, dim)
        nn.init.constant_(self.gate.bias, gate_bias)
        self.norm = nn.LayerNorm(dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.norm(x)
        return x + torch.sigmoid(self.gate(h)) * self.body(h)


class _TokenMixing(nn.Module):
    def __init__(self, n_tokens: int, hidden: int) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(n_tokens, hidden), nn.GELU(), nn.Linear(hidden, n_tokens)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x.transpose(1, 2)).transpose(1, 2)


class TileTokenEncoder(_Scaled):
    """MLP-Mixer over tiles with gated residual updates and gated token selection.

    The observation is cut along its width into ``n_tiles`` tiles; each tile becomes one
    token (images are average-pooled to ``token_pool`` pixels a side first), plus a
    learned position embedding, and passes through gated residual blocks (mixing across
    tiles too when ``token_mixing``, through a gate that starts nearly shut).

    The encoder returns one feature vector *per token*. Each token gets its own code and
    its own inverse prediction, and a selection gate over token positions weighs their
    losses: the gate moves to the tile whose codes predict the actions on *held-out*
    data (a tile that merely memorises its own training block does not), and the code
    of an observation is the code of the selected token. A single token cannot act as
    a time stamp the way a mixture of all tiles can, so this prior keeps the exogenous
    tiles out of the code instead of merely down-weighting them.
    """

    def __init__(self, obs_shape: tuple[int, ...], low: float, high: float, config: EncoderConfig):
        super().__init__(obs_shape, low, high)
        height, width = obs_shape[0], obs_shape[1]
        self.tile_width = config.tile_width or height
        if width % self.tile_width:
            raise ValueError(
                f"observation width {width} is not a multiple of tile_width {self.tile_width}"
            )
        self.n_tiles = width // self.tile_width
        self.pool = 1
        if len(obs_shape) == 3:
            self.pool = max(1, max(height, self.tile_width) // config.token_pool)
        token_size = (height // self.pool) * (self.tile_width // self.pool)
        token_size *= obs_shape[2] if len(obs_shape) == 3 else 1
        self._statistics_for((self.n_tiles, token_size))
        dim = config.token_dim
        self.embed = nn.Sequential(
            nn.Linear(token_size, config.hidden), nn.GELU(), nn.Linear(config.hidden, dim)
        )
        self.position = nn.Parameter(torch.zeros(self.n_tiles, dim))
        blocks: list[nn.Module] = []
        for _ in range(config.mixer_depth):
            if config.token_mixing:
                # starts nearly shut: tokens keep to their own tile unless mixing pays
                mixing = _TokenMixing(self.n_tiles, 4 * self.n_tiles)
                blocks.append(GatedResidual(mixing, dim, gate_bias=-4.0))
            channel = nn.Sequential(nn.Linear(dim, dim), nn.GELU(), nn.Linear(dim, dim))
            blocks.append(GatedResidual(channel, dim))
        self.blocks = nn.Sequential(*blocks)
        self.head = nn.Sequential(nn.LayerNorm(dim), nn.Linear(dim, config.out_dim))
        # set by the trainer from each token's held-out inverse loss (see training.py)
        self.register_buffer("gate_logits", torch.zeros(self.n_tiles))
        self.token_mixing = config.token_mixing

    def prepared(self, obs: torch.Tensor, only: int | None = None) -> torch.Tensor:
        """``[B, n_tiles, token_size]``: each tile flattened (images pooled first); with
        ``only``, ``[B, 1, token_size]`` for that tile, cut out before any float work."""
        n_tiles = self.n_tiles
        if only is not None:
            obs = obs[:, :, only * self.tile_width : (only + 1) * self.tile_width]
            n_tiles = 1
        x = self.scaled(obs)
        batch, height = x.shape[0], x.shape[1]
        if x.dim() == 3:  # grid (B, H, W)
            x = x.reshape(batch, height, n_tiles, self.tile_width).permute(0, 2, 1, 3)
            return x.reshape(batch, n_tiles, -1)
        channels = x.shape[3]
        x = x.reshape(batch, height, n_tiles, self.tile_width, channels)
        x = x.permute(0, 2, 4, 1, 3).reshape(batch * n_tiles, channels, height, self.tile_width)
        if self.pool > 1:
            x = F.avg_pool2d(x, self.pool)
        return x.reshape(batch, n_tiles, -1)

    def tokens(
        self, obs: torch.Tensor, only: int | None = None, from_prepared: bool = False
    ) -> torch.Tensor:
        """The standardised tile tokens (see :meth:`prepared`); ``from_prepared``: ``obs``
        is :meth:`prepared`'s output for all tiles already."""
        index = slice(None) if only is None else slice(only, only + 1)
        x = obs[:, index] if from_prepared else self.prepared(obs, only)
        return (x - self.mean[index]) * self.inv_std[index]

    def token_weights(self) -> torch.Tensor:
        """``[n_tiles]`` softmax weights of the selection gate; weights below
        :data:`MIN_TOKEN_WEIGHT` are exactly 0."""
        weights = torch.softmax(self.gate_logits, dim=0)
        return weights.masked_fill(weights < MIN_TOKEN_WEIGHT, 0.0)

    def code_columns(self) -> slice | None:
        """The observation columns (axis 2) that the code depends on: the selected tile's,
        or None while tokens mix across tiles (then every column matters)."""
        if self.token_mixing:
            return None
        start = self.selected_token() * self.tile_width
        return slice(start, start + self.tile_width)

    @torch.no_grad()
    def point_gate(self, token_losses: torch.Tensor) -> None:
        """Point the selection gate at the tiles with the lowest held-out loss
        (``[n_tiles]``), sharpened by :data:`GATE_TEMPERATURE`."""
        self.gate_logits.copy_(-(token_losses - token_losses.min()) / GATE_TEMPERATURE)

    def selected_token(self) -> int:
        """Index of the tile whose code is the observation's code."""
        return int(self.gate_logits.argmax())

    def forward(
        self, obs: torch.Tensor, only: int | None = None, from_prepared: bool = False
    ) -> torch.Tensor:
        """``[B, n_tiles, out_dim]`` per-token features, or ``[B, out_dim]`` for tile ``only``.

        Without token mixing the tiles never interact, so encoding one tile costs a
        ``n_tiles``-th of encoding them all (the selected tile, once quantizing).
        """
        if only is not None and not self.token_mixing:
            token = self.embed(self.tokens(obs, only, from_prepared))
            return self.head(self.blocks(token + self.position[only : only + 1]))[:, 0]
        tokens = self.embed(self.tokens(obs, None, from_prepared))
        h = self.head(self.blocks(tokens + self.position))
        return h if only is None else h[:, only]
