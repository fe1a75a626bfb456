"""The information bottleneck: a Gaussian VIB, then a discrete quantizer.

The paper passes the encoder's features through a Gaussian variational information
bottleneck (Alemi et al.) and then vector quantization (van den Oord et al.): the first
makes the representation cheap in bits, the second turns it into a discrete latent
state. Both are written here rather than taken from a library because AC-State needs
three things at once that are small to write and awkward to get from one: exact
determinism under a seed on a CPU, dead-code restarts that can be switched off once
training settles (restarts late in training split states), and the codebook usage and
perplexity figures that the trainer logs.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

QUANTIZERS = ("vq", "fsq")
EXACT_DISTANCES = "donot_use_mm_for_euclid_dist"
"""``torch.cdist``'s mode that gives the same distance for a row whatever its batch."""


@dataclass(frozen=True)
class BottleneckConfig:
    """Bottleneck settings.

    Attributes:
        latent_dim: size of the Gaussian latent and of each code vector.
        quantizer: ``"vq"`` (EMA vector quantization) or ``"fsq"`` (finite scalar).
        n_codes: codebook size for ``"vq"`` (use more than the expected state count).
        fsq_levels: levels per dimension for ``"fsq"`` (``n_codes`` is their product).
        ema_decay: EMA decay of the VQ codebook.
        dead_code_threshold: a code whose EMA usage falls below this is restarted on a
            random batch vector (while restarts are enabled).
    """

    latent_dim: int = 16
    quantizer: str = "vq"
    n_codes: int = 128
    fsq_levels: tuple[int, ...] = (5, 5, 5)
    ema_decay: float = 0.95
    dead_code_threshold: float = 0.02

    @property
    def num_codes(self) -> int:
        if self.quantizer == "fsq":
            return int(torch.tensor(self.fsq_levels).prod())
        return self.n_codes


class GaussianBottleneck(nn.Module):
    """Features -> the mean and log-variance of a Gaussian latent, with its per-row KL.

    The quantizer acts on the mean, so codes are deterministic; the noise is added to the
    quantized vector (:meth:`noisy`) during training, which is what limits the
    information the inverse model can read from a code. The trainer switches the noise
    off (``noise_enabled``) for a warm-up that restarts at chance (see
    ``TrainConfig.narrow_restart``).
    """

    def __init__(self, in_dim: int, latent_dim: int) -> None:
        super().__init__()
        self.noise_enabled = True
        self.proj = nn.Linear(in_dim, 2 * latent_dim)
        with torch.no_grad():  # start with little noise so the encoder can learn at all
            self.proj.bias[latent_dim:].fill_(-4.0)

    def forward(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        mu, log_var = self.proj(h).chunk(2, dim=-1)
        log_var = log_var.clamp(-10.0, 5.0)
        kl = 0.5 * (mu.pow(2) + log_var.exp() - log_var - 1.0).sum(-1)
        return mu, log_var, kl

    def noisy(self, vectors: torch.Tensor, log_var: torch.Tensor) -> torch.Tensor:
        if not (self.training and self.noise_enabled):
            return vectors
        return vectors + torch.randn_like(vectors) * (0.5 * log_var).exp()


@dataclass
class Quantized:
    """A quantizer's output: straight-through vectors, code ids, per-row commitment loss."""

    vectors: torch.Tensor
    codes: torch.Tensor
    commitment: torch.Tensor


class VectorQuantizer(nn.Module):
    """EMA vector quantization with k-means initialisation, merging and dead-code restarts.

    Until :meth:`initialise` is called (the trainer does so after a warm-up) it passes
    vectors through unchanged, so the encoder first learns features worth clustering.
    The codebook then starts from k-means on those features. Codes closer together than
    the bottleneck's noise carry no information the inverse model can use, so
    :meth:`merge_close` parks all but one of them; this keeps one code per state.

    Codes further apart that the inverse model still cannot tell apart (one state split
    by exogenous noise) are merged by :meth:`merge`: the ``alias`` buffer maps each
    code vector to the code it reports, so a merged code's observations keep their
    nearest vector but take the id and vector of the code they merged into.
    """

    PARKED = 1e6

    def __init__(self, n_codes: int, dim: int, decay: float, dead_code_threshold: float) -> None:
        super().__init__()
        self.n_codes, self.decay, self.dead_threshold = n_codes, decay, dead_code_threshold
        self.register_buffer("codebook", torch.zeros(n_codes, dim))
        self.register_buffer("cluster_size", torch.zeros(n_codes))
        self.register_buffer("embed_sum", torch.zeros(n_codes, dim))
        self.register_buffer("initialised", torch.tensor(False))
        self.register_buffer("alias", torch.arange(n_codes))
        self.restarts_enabled = False

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs) -> None:
        """States saved before codes could merge have no ``alias``: no code merged."""
        state_dict.setdefault(prefix + "alias", torch.arange(self.n_codes))
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def nearest(self, z: torch.Tensor) -> torch.Tensor:
        """Index of the nearest code vector for each row of ``z`` (before aliasing).

        Distances are computed directly, not by torch's matrix-product shortcut
        (``|z|^2 + |c|^2 - 2 z.c``), which cdist takes for batches over 25 rows: that
        shortcut loses the digits that break near-ties, so one observation's code depended
        on the batch it came in (41 of 400 NineMaze frames differed between one-row and
        400-row calls on a random encoder; 13 still do, from the encoder's own rounding
        on near-equal code vectors). Direct distances cost 1.3x at 128 codes.
        """
        return torch.cdist(z, self.codebook, compute_mode=EXACT_DISTANCES).argmin(dim=1)

    def assign(self, z: torch.Tensor) -> torch.Tensor:
        """Code id for each row of ``z``: its nearest vector's, after merges."""
        return self.alias[self.nearest(z)]

    def forward(self, z: torch.Tensor) -> Quantized:
        if not bool(self.initialised):
            return _passthrough(z)
        nearest = self.nearest(z.detach())
        if self.training:
            self._ema_update(z.detach(), nearest)
        codes = self.alias[nearest]
        quantized = self.codebook[codes]
        commitment = (z - quantized.detach()).pow(2).mean(-1)
        return Quantized(z + (quantized - z).detach(), codes, commitment)

    @torch.no_grad()
    def initialise(self, z: torch.Tensor, iterations: int = 20) -> None:
        """Start the codebook from k-means (k-means++ seeding) on feature vectors ``z``."""
        centres = _kmeans_pp_seeds(z, self.n_codes)
        for _ in range(iterations):
            codes = torch.cdist(z, centres).argmin(dim=1)
            counts = torch.bincount(codes, minlength=self.n_codes).float()
            sums = torch.zeros_like(centres).index_add_(0, codes, z)
            used = counts > 0
            centres[used] = sums[used] / counts[used, None]
        counts = torch.bincount(torch.cdist(z, centres).argmin(dim=1), minlength=self.n_codes)
        share = counts.float() / len(z) * self.n_codes
        self.codebook.copy_(centres)
        self.cluster_size.copy_(share)
        self.embed_sum.copy_(centres * share[:, None])
        self.alias.copy_(torch.arange(self.n_codes, device=self.alias.device))
        self.initialised.fill_(True)

    @torch.no_grad()
    def reset(self) -> None:
        """Back to passthrough: the next :meth:`initialise` starts a fresh codebook (used when
        refitting a warm-started encoder on data with states it has not coded yet)."""
        self.codebook.zero_()
        self.cluster_size.zero_()
        self.embed_sum.zero_()
        self.alias.copy_(torch.arange(self.n_codes, device=self.alias.device))
        self.initialised.fill_(False)

    def representatives(self) -> torch.Tensor:
        """Ids of the codes that can be reported: not parked, not merged into another."""
        index = torch.arange(self.n_codes, device=self.alias.device)
        return index[(self.alias == index) & (self.codebook[:, 0] < self.PARKED / 2)]

    @torch.no_grad()
    def merge(self, code: int, into: int) -> None:
        """Report ``code`` (and every code merged into it) as ``into`` from now on."""
        target = self.alias[into].clone()
        self.alias[self.alias == code] = target

    @torch.no_grad()
    def merge_close(self, tolerance: float) -> int:
        """Park every code within ``tolerance`` of a more used one; return how many."""
        order = torch.argsort(self.cluster_size, descending=True)
        active = order[(self.codebook[order, 0] < self.PARKED / 2) & (self.alias[order] == order)]
        kept: list[int] = []
        parked = 0
        for index in active.tolist():
            if kept:
                distances = torch.cdist(self.codebook[index : index + 1], self.codebook[kept])[0]
                if float(distances.min()) < tolerance:
                    self._park(index, kept[int(distances.argmin())])
                    parked += 1
                    continue
            kept.append(index)
        return parked

    def _park(self, index: int, into: int) -> None:
        """Move ``index``'s vector out of reach; codes merged into it report ``into``."""
        self.merge(index, into)
        self.codebook[index] = self.PARKED
        self.embed_sum[index] = 0.0
        self.cluster_size[index] = 0.0

    @torch.no_grad()
    def _ema_update(self, z: torch.Tensor, codes: torch.Tensor) -> None:
        counts = torch.bincount(codes, minlength=self.n_codes).float()
        sums = torch.zeros_like(self.embed_sum).index_add_(0, codes, z)
        self.cluster_size.mul_(self.decay).add_(counts * (1 - self.decay) / len(z) * self.n_codes)
        self.embed_sum.mul_(self.decay).add_(sums * (1 - self.decay) / len(z) * self.n_codes)
        used = self.cluster_size > 1e-6
        self.codebook[used] = self.embed_sum[used] / self.cluster_size[used, None]
        if self.restarts_enabled:
            own = self.alias == torch.arange(self.n_codes, device=self.alias.device)
            dead = torch.nonzero((self.cluster_size < self.dead_threshold) & own).flatten()
            if dead.numel():
                picks = z[torch.randint(len(z), (dead.numel(),), device=z.device)]
                self.codebook[dead] = picks
                self.embed_sum[dead] = picks
                self.cluster_size[dead] = 1.0


def _passthrough(z: torch.Tensor) -> Quantized:
    """Before quantization starts: vectors unchanged, code 0, no commitment."""
    shape = z.shape[:-1]
    return Quantized(z, torch.zeros(shape, dtype=torch.long, device=z.device), z.new_zeros(shape))


def _kmeans_pp_seeds(z: torch.Tensor, k: int) -> torch.Tensor:
    """k-means++ seeding: each new centre drawn with probability proportional to D^2."""
    centres = [z[torch.randint(len(z), (1,))]]
    nearest = torch.cdist(z, centres[0]).squeeze(1).pow(2)
    for _ in range(k - 1):
        if float(nearest.sum()) <= 0:
            centres.append(z[torch.randint(len(z), (1,))])
            continue
        pick = torch.multinomial(nearest / nearest.sum(), 1)
        centres.append(z[pick])
        nearest = torch.minimum(nearest, torch.cdist(z, z[pick]).squeeze(1).pow(2))
    return torch.cat(centres).clone()


class FiniteScalarQuantizer(nn.Module):
    """Finite scalar quantization (Mentzer et al.): round each bounded dimension to levels."""

    def __init__(self, dim: int, levels: tuple[int, ...]) -> None:
        super().__init__()
        self.proj = nn.Linear(dim, len(levels))
        self.out = nn.Linear(len(levels), dim)
        self.register_buffer("levels", torch.tensor(levels, dtype=torch.float32), persistent=False)
        radix = torch.cumprod(torch.tensor((1, *levels[:-1])), 0)
        self.register_buffer("radix", radix, persistent=False)
        self.register_buffer("initialised", torch.tensor(False))
        self.n_codes = int(torch.tensor(levels).prod())
        self.restarts_enabled = False

    def initialise(self, z: torch.Tensor) -> None:
        """Switch rounding on (after the trainer's warm-up); ``z`` is not needed."""
        self.initialised.fill_(True)

    def reset(self) -> None:
        """Back to passthrough until :meth:`initialise` (see :meth:`VectorQuantizer.reset`)."""
        self.initialised.fill_(False)

    def merge_close(self, tolerance: float) -> int:
        """Scalar codes sit on a fixed grid: nothing to merge."""
        return 0

    def forward(self, z: torch.Tensor) -> Quantized:
        if not bool(self.initialised):
            return _passthrough(z)
        half = (self.levels - 1) / 2
        bounded = torch.tanh(self.proj(z)) * half
        rounded = bounded + (torch.round(bounded) - bounded).detach()
        digits = (torch.round(bounded) + half).long()
        codes = (digits * self.radix).sum(-1)
        return Quantized(self.out(rounded / half.clamp(min=1)), codes, z.new_zeros(len(z)))


def build_quantizer(config: BottleneckConfig) -> VectorQuantizer | FiniteScalarQuantizer:
    if config.quantizer not in QUANTIZERS:
        raise ValueError(f"unknown quantizer {config.quantizer!r}; use one of {QUANTIZERS}")
    if config.quantizer == "fsq":
        return FiniteScalarQuantizer(config.latent_dim, config.fsq_levels)
    return VectorQuantizer(
        config.n_codes, config.latent_dim, config.ema_decay, config.dead_code_threshold
    )


def codebook_stats(codes: torch.Tensor, n_codes: int) -> tuple[int, float]:
    """(codes used, perplexity) of a batch of code ids."""
    counts = torch.bincount(codes.flatten(), minlength=n_codes).float()
    probs = counts / counts.sum().clamp(min=1)
    entropy = -(probs[probs > 0] * probs[probs > 0].log()).sum()
    return int((counts > 0).sum()), float(entropy.exp())
