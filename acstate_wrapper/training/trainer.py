"""Training an AC-State encoder on a trajectory.

:func:`train` samples pairs ``(t, k)`` among random-action steps of the earlier time
block, minimises the objective plus the bottleneck losses on both ends, validates on the
later time block, keeps the best checkpoint by validation loss and stops early.

It also watches for *memorisation*: with temporally correlated exogenous noise an
encoder can turn its codes into time stamps, so that the training inverse loss falls far
below what the endogenous state allows while the held-out loss rises. When the gap
between held-out and training loss (both measured the same way, in evaluation mode)
grows past ``memorisation_gap`` nats, a :class:`MemorisationWarning` names the symptom.
"""

from __future__ import annotations

import copy
import os
import warnings
from dataclasses import dataclass, field, replace

import gymnasium as gym
import numpy as np
import torch
from tqdm.auto import tqdm

from acstate_wrapper.data import Trajectory, eligible_steps, sample_pairs
from acstate_wrapper.nn.bottleneck import BottleneckConfig, codebook_stats
from acstate_wrapper.nn.encoders import EncoderConfig
from acstate_wrapper.nn.model import ACStateModel, ModelConfig
from acstate_wrapper.training.objectives import PairBatch, encode_pair, get_objective, per_token_nll

GATE_TEMPERATURE = 0.02
"""Nats: a tile whose held-out loss is 0.1 below another's gets ~150x its weight."""


class MemorisationWarning(UserWarning):
    """The encoder fits the training block far better than the held-out block."""


@dataclass(frozen=True)
class TrainConfig:
    """How to train (every field has a default that works on the built-in envs).

    Attributes:
        objective: a name from :data:`acstate_wrapper.training.objectives.OBJECTIVES`.
        max_k: the largest horizon ``K`` of the multi-step inverse model; near the
            diameter of the endogenous state space is a good choice.
        steps: gradient steps at most.
        batch_size: pairs per step.
        lr: Adam learning rate.
        kl_weight: weight of the Gaussian bottleneck's KL (reached after warm-up).
        kl_warmup: fraction of ``steps`` over which the KL weight rises from 0, starting
            when quantisation starts (a KL from the first step collapses the posterior
            before the inverse model has found any signal).
        commitment_weight: weight of the quantiser's commitment loss.
        quantize_after: fraction of ``steps`` trained without quantisation (warm-up);
            then the codebook starts from k-means on the learned features.
        warmup_k: the largest horizon used during the warm-up, where short horizons give
            the strongest signal for finding the controlled features.
        short_k_fraction: once quantising, the fraction of each batch still drawn with
            ``k <= warmup_k``. Long horizons alone barely penalise merging two
            neighbouring states, so as the KL grows the codes of neighbours would merge;
            short ones keep every state the actions can tell apart.
        settle: fraction of ``steps``, from the start of quantisation, during which the
            encoder is frozen while the inverse head adapts to the codes and to horizons
            up to ``max_k`` (the head's first large gradients would otherwise push
            features across code boundaries and merge states for good).
        finetune_lr: the encoder's learning rate once quantising, as a fraction of
            ``lr``: codes stay put while the KL and the long horizons refine them.
        merge_tolerance: codes closer than this many noise standard deviations of the
            Gaussian bottleneck are merged at every validation (they carry nothing the
            inverse model can tell apart).
        restart_until: fraction of ``steps`` during which dead codes are restarted on
            random features (0: never; restarts late in training split states).
        val_fraction: the fraction of the trajectory held out for validation.
        val_blocks: the validation part is the last ``val_fraction`` of each of this many
            equal time blocks (1: the end of the trajectory; see
            :meth:`~acstate_wrapper.data.Trajectory.split`).
        eval_every: steps between validations.
        patience: validations without improvement before stopping (counted once
            quantisation is on).
        memorisation_gap: held-out minus training loss (nats) that triggers a warning.
        seed: seeds torch and the pair sampler.
        num_threads: torch CPU threads; None uses :func:`default_num_threads`.
        encoder: encoder architecture.
        bottleneck: bottleneck settings.
    """

    objective: str = "acstate"
    max_k: int = 16
    steps: int = 3000
    batch_size: int = 256
    lr: float = 1e-3
    kl_weight: float = 1e-3
    kl_warmup: float = 0.2
    commitment_weight: float = 0.25
    quantize_after: float = 0.4
    warmup_k: int = 4
    short_k_fraction: float = 0.5
    settle: float = 0.05
    finetune_lr: float = 0.0
    merge_tolerance: float = 0.5
    restart_until: float = 0.0
    val_fraction: float = 0.2
    val_blocks: int = 1
    eval_every: int = 100
    patience: int = 8
    memorisation_gap: float = 0.5
    seed: int = 0
    num_threads: int | None = None
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    bottleneck: BottleneckConfig = field(default_factory=BottleneckConfig)

    def __post_init__(self) -> None:
        """Refuse settings that cannot train (``steps=0``, ``max_k=0``, ``n_codes=0``, ...)
        with a ValueError or TypeError naming the field, before any data is touched."""
        from exo_envs.validation import check_choice, check_float, check_int

        get_objective(self.objective)
        for name, low in (("max_k", 1), ("steps", 1), ("batch_size", 1), ("warmup_k", 1)):
            check_int(getattr(self, name), name, low)
        for name in ("val_blocks", "eval_every", "patience"):
            check_int(getattr(self, name), name, 1)
        check_int(self.seed, "seed", 0)
        if self.num_threads is not None:
            check_int(self.num_threads, "num_threads", 1)
        for name in ("lr", "kl_weight", "commitment_weight", "finetune_lr", "merge_tolerance"):
            check_float(getattr(self, name), name, 0.0)
        for name in ("kl_warmup", "quantize_after", "short_k_fraction", "settle"):
            check_float(getattr(self, name), name, 0.0, 1.0)
        check_float(self.restart_until, "restart_until", 0.0, 1.0)
        check_float(self.memorisation_gap, "memorisation_gap", 0.0)
        if not self.lr > 0:
            raise ValueError(f"lr must be > 0, got {self.lr}")
        if not 0.0 < check_float(self.val_fraction, "val_fraction", 0.0, 1.0) < 1.0:
            raise ValueError(f"val_fraction must be in (0, 1), got {self.val_fraction}")
        if not isinstance(self.encoder, EncoderConfig):
            raise TypeError(f"encoder must be an EncoderConfig, got {type(self.encoder).__name__}")
        if not isinstance(self.bottleneck, BottleneckConfig):
            raise TypeError(
                f"bottleneck must be a BottleneckConfig, got {type(self.bottleneck).__name__}"
            )
        check_choice(self.encoder.kind, "encoder.kind", ("auto", "mlp", "cnn", "tiles"))
        for name in ("hidden", "out_dim", "token_dim", "token_pool", "cnn_input"):
            check_int(getattr(self.encoder, name), f"encoder.{name}", 1)
        check_choice(self.bottleneck.quantizer, "bottleneck.quantizer", ("vq", "fsq"))
        check_int(self.bottleneck.n_codes, "bottleneck.n_codes (the codebook size)", 1)
        check_int(self.bottleneck.latent_dim, "bottleneck.latent_dim", 1)


@dataclass
class TrainResult:
    """The trained model (best validation checkpoint) and what happened on the way."""

    model: ACStateModel
    history: list[dict[str, float]]
    best_step: int
    memorised: bool


def for_objective(config: TrainConfig) -> TrainConfig:
    """``config`` with its horizons capped where its objective needs (the one-step
    inverse and forward models see ``k = 1`` only)."""
    spec = get_objective(config.objective)
    max_k = config.max_k if spec.max_k is None else min(config.max_k, spec.max_k)
    return replace(config, max_k=max_k, warmup_k=min(config.warmup_k, max_k))


def default_num_threads() -> int:
    """Torch CPU threads for training: ``OMP_NUM_THREADS`` if set, else every core up to 4.

    Small networks gain little beyond 4 threads, and processes sharing the cores (test
    workers, vectorised envs) each set ``OMP_NUM_THREADS=1`` so they do not
    oversubscribe the CPU, which slows every process many times over.
    """
    configured = os.environ.get("OMP_NUM_THREADS", "")
    if configured.isdigit() and int(configured) > 0:
        return int(configured)
    return min(4, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1)


def observation_bounds(
    trajectory: Trajectory, observation_space: gym.spaces.Space | None
) -> tuple[float, float]:
    """Scalar bounds used to scale observations to [0, 1]: the space's, else the data's."""
    if isinstance(observation_space, gym.spaces.Box):
        low, high = float(np.min(observation_space.low)), float(np.max(observation_space.high))
        if np.isfinite(low) and np.isfinite(high) and high > low:
            return low, high
    return float(trajectory.observations.min()), float(trajectory.observations.max())


def model_config_for(
    trajectory: Trajectory, config: TrainConfig, observation_space: gym.spaces.Space | None = None
) -> ModelConfig:
    low, high = observation_bounds(trajectory, observation_space)
    spec = get_objective(config.objective)
    return ModelConfig(
        obs_shape=trajectory.obs_shape,
        obs_dtype=str(trajectory.observations.dtype),
        obs_low=low,
        obs_high=high,
        n_actions=trajectory.n_actions,
        max_k=config.max_k,
        encoder=config.encoder,
        bottleneck=config.bottleneck,
        head=spec.head,
    )


PREPARED_CACHE_BYTES = 1 << 30
"""The most memory :class:`_PairSource` spends on prepared encoder inputs for one part."""


class _PairSource:
    """Pairs ``(x_t, x_{t+k}, a_t, k)`` from one part of the trajectory.

    When the objective reads no raw observations, the encoder's parameter-free input
    preparation (scaling, channels first, pooling image tiles) runs once over the part
    and the batches carry its output (if it fits in :data:`PREPARED_CACHE_BYTES`): on
    NineMaze pixels, preparing each batch afresh cost ten times the network's forward
    and backward pass.
    """

    def __init__(self, part: Trajectory, model: ACStateModel, cache: bool) -> None:
        self.part = part
        self.inputs = _prepared_inputs(model, part.observations) if cache else None

    def batch(self, t: np.ndarray, k: np.ndarray) -> PairBatch:
        if self.inputs is None:
            source = self.part.observations
            now, later = torch.from_numpy(source[t]), torch.from_numpy(source[t + k])
        else:
            now, later = self.inputs[t], self.inputs[t + k]
        return PairBatch(
            now=now,
            later=later,
            actions=torch.from_numpy(self.part.actions[t]),
            k=torch.from_numpy(k),
            prepared=self.prepared,
        )

    def sample(self, n_pairs: int, max_k: int, rng: np.random.Generator) -> PairBatch:
        return self.batch(*sample_pairs(self.part, n_pairs, max_k, rng))

    def spread_sample(self, n_sample: int = 4096, raw: bool = False) -> torch.Tensor:
        """Encoder inputs (prepared when :attr:`prepared`, raw observations with ``raw``) of
        up to ``n_sample`` evenly spaced random-action steps."""
        steps = eligible_steps(self.part)
        index = steps[np.linspace(0, len(steps) - 1, min(n_sample, len(steps))).astype(np.int64)]
        if self.inputs is None or raw:
            return torch.from_numpy(self.part.observations[index])
        return self.inputs[index]

    @property
    def prepared(self) -> bool:
        """Whether batches carry prepared encoder inputs rather than raw observations."""
        return self.inputs is not None


@torch.no_grad()
def _prepared_inputs(
    model: ACStateModel, observations: np.ndarray, chunk: int = 256
) -> torch.Tensor | None:
    """``model.encoder.prepared`` of every observation, or None if over the budget."""
    first = model.encoder.prepared(torch.from_numpy(observations[:1]))
    if first.numel() * first.element_size() * len(observations) > PREPARED_CACHE_BYTES:
        return None
    inputs = torch.empty((len(observations), *first.shape[1:]), dtype=first.dtype)
    for start in range(0, len(observations), chunk):
        rows = torch.from_numpy(observations[start : start + chunk])
        inputs[start : start + chunk] = model.encoder.prepared(rows)
    return inputs


def _training_batch(
    pairs: _PairSource, config: TrainConfig, quantising: bool, rng: np.random.Generator
) -> PairBatch:
    """Pairs with ``k <= warmup_k`` while warming up (their inverse signal is the
    strongest); once quantising, ``short_k_fraction`` of them still are, the rest reach
    ``max_k``."""
    short_k = min(config.max_k, config.warmup_k)
    n_short = config.batch_size
    if quantising:
        n_short = round(config.batch_size * config.short_k_fraction)
    t_short, k_short = sample_pairs(pairs.part, n_short, short_k, rng)
    t_long, k_long = sample_pairs(pairs.part, config.batch_size - n_short, config.max_k, rng)
    return pairs.batch(np.concatenate([t_short, t_long]), np.concatenate([k_short, k_long]))


def _optimiser(model: ACStateModel, lr: float) -> torch.optim.Adam:
    """Adam with the encoder and Gaussian bottleneck in group 0 (their rate changes once
    quantising, see :class:`TrainConfig`) and the inverse head in group 1."""
    encoder = [*model.encoder.parameters(), *model.gaussian.parameters()]
    ids = {id(p) for p in encoder}
    rest = [p for p in model.parameters() if id(p) not in ids]
    return torch.optim.Adam([{"params": encoder}, {"params": rest}], lr=lr)


def _warm_up_done(model: ACStateModel, step: int, config: TrainConfig) -> bool:
    """Quantise once ``quantize_after`` has passed and, for tile tokens, the selection
    gate has settled on one tile (weight above 0.9), or at the latest at half-way."""
    if step <= config.quantize_after * config.steps:
        return False
    if model.tokenised and step <= 0.5 * config.steps:
        return float(model.encoder.token_weights().detach().max()) > 0.9
    return True


@torch.no_grad()
def _start_quantising(model: ACStateModel, pairs: _PairSource) -> None:
    """Initialise the codebook from k-means on features of evenly spaced steps.

    From raw observations: a CNN reads its cached (contiguous) inputs and its
    channels-last ones from raw frames with differences of 1e-8, which k-means would carry
    into different codebooks than the measured benchmarks started from.
    """
    model.eval()
    features = model.features(pairs.spread_sample(raw=True))
    model.quantizer.initialise(features)
    model.train()


class _Evaluator:
    """Inverse loss on a fixed set of pairs, in evaluation mode (codes without noise)."""

    def __init__(
        self, pairs: _PairSource, max_k: int, n_pairs: int, seed: int, warmup_k: int = 4
    ) -> None:
        rng = np.random.default_rng(seed)
        self.batch = pairs.sample(n_pairs, max_k, rng)
        self.short = pairs.sample(n_pairs, min(warmup_k, max_k), rng)

    @torch.no_grad()
    def update_gate(self, model: ACStateModel) -> None:
        """Point the token-selection gate at the tokens with the lowest held-out loss."""
        model.eval()
        now, later = encode_pair(model, self.short)
        logits = model.inverse_logits(now.quantized.vectors, later.quantized.vectors, self.short.k)
        losses = per_token_nll(logits, self.short.actions)
        model.encoder.gate_logits.copy_(-(losses - losses.min()) / GATE_TEMPERATURE)
        model.train()

    @torch.no_grad()
    def noise_std(self, model: ACStateModel) -> float:
        """Mean standard deviation of the Gaussian bottleneck's noise on these steps."""
        model.eval()
        log_var = model.forward_encode(self.batch.now, self.batch.prepared).log_var
        model.train()
        return float((0.5 * log_var).exp().mean())

    @torch.no_grad()
    def loss(self, model: ACStateModel, objective) -> tuple[float, torch.Tensor]:
        model.eval()
        terms = objective(model, self.batch)
        codes = model.forward_encode(self.batch.now, self.batch.prepared).quantized.codes
        model.train()
        return float(terms["inverse"]), codes


def train(
    trajectory: Trajectory,
    config: TrainConfig | None = None,
    observation_space: gym.spaces.Space | None = None,
    progress: bool = True,
    model: ACStateModel | None = None,
) -> TrainResult:
    """Fit an AC-State encoder to ``trajectory``; see the module docstring.

    Args:
        trajectory: one long trajectory (see :mod:`acstate_wrapper.data`).
        config: training settings; the defaults work on the built-in environments.
        observation_space: the env's space, for the scaling bounds (optional).
        progress: show a progress bar with train/validation loss and codes used.
        model: continue from this model (warm start) instead of a fresh one.
    """
    config = for_objective(config or TrainConfig())
    objective = get_objective(config.objective)
    if len(trajectory) < config.max_k + 1:
        raise ValueError(
            f"the trajectory has {len(trajectory)} steps, fewer than max_k + 1 = "
            f"{config.max_k + 1}; collect more steps or lower max_k"
        )
    observations = trajectory.observations
    if observations.dtype.kind == "f" and not np.isfinite(observations).all():
        raise ValueError(
            "the trajectory's observations contain NaN or inf; clean them before training "
            "(an encoder trained on them would be garbage)"
        )
    train_part, val_part = trajectory.split(config.val_fraction, config.val_blocks)
    eligible_steps(train_part)
    eligible_steps(val_part)
    torch.set_num_threads(config.num_threads or default_num_threads())
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    fresh = model is None
    if model is None:
        model = ACStateModel(model_config_for(trajectory, config, observation_space))
    elif model.config.obs_shape != trajectory.obs_shape:
        raise ValueError(
            f"warm-start model expects observations {model.config.obs_shape}, the trajectory "
            f"has {trajectory.obs_shape}"
        )
    model.train()
    optimiser = _optimiser(model, config.lr)
    cache = not objective.reads_observations
    train_pairs = _PairSource(train_part, model, cache)
    val_pairs = _PairSource(val_part, model, cache)
    if fresh:
        model.encoder.fit_statistics(train_pairs.spread_sample(), train_pairs.prepared)
    n_eval = min(2048, max(256, len(eligible_steps(val_part))))
    val_eval = _Evaluator(val_pairs, config.max_k, n_eval, config.seed + 1, config.warmup_k)
    train_eval = _Evaluator(train_pairs, config.max_k, n_eval, config.seed + 2)

    history: list[dict[str, float]] = []
    best = (float("inf"), 0, copy.deepcopy(model.state_dict()))
    stale, memorised = 0, False
    bar = tqdm(range(1, config.steps + 1), desc="training", disable=not progress, leave=False)
    running = 0.0
    quantizer = model.quantizer
    kl_start = 0  # a warm-started model is quantising already
    for step in bar:
        quantizer.restarts_enabled = step <= config.restart_until * config.steps
        if not bool(quantizer.initialised) and _warm_up_done(model, step, config):
            _start_quantising(model, train_pairs)
            kl_start = step
        if bool(quantizer.initialised):
            settled = step - kl_start > config.settle * config.steps
            optimiser.param_groups[0]["lr"] = config.lr * config.finetune_lr * settled
        batch = _training_batch(train_pairs, config, bool(quantizer.initialised), rng)
        terms = objective(model, batch)
        warm = 0.0
        if bool(quantizer.initialised):
            warm = min(1.0, (step - kl_start) / max(1.0, config.kl_warmup * config.steps))
        loss = (
            sum(value for name, value in terms.items() if name not in ("kl", "commitment"))
            + warm * config.kl_weight * terms["kl"]
            + config.commitment_weight * terms["commitment"]
        )
        if not torch.isfinite(loss):
            raise FloatingPointError(
                f"the training loss became {float(loss)} at step {step}; lower the learning "
                f"rate (now {config.lr}) or check the observations for NaN/inf"
            )
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()
        inverse = float(terms["inverse"].detach())
        running = 0.9 * running + 0.1 * inverse if step > 1 else inverse

        if step % config.eval_every and step != config.steps:
            continue
        if not bool(quantizer.initialised):
            if model.tokenised:
                val_eval.update_gate(model)
            continue
        noise_std = float(val_eval.noise_std(model))
        quantizer.merge_close(config.merge_tolerance * noise_std)
        val_loss, codes = val_eval.loss(model, objective)
        train_loss, _ = train_eval.loss(model, objective)
        used, perplexity = codebook_stats(codes, model.n_codes)
        record = {
            "step": step,
            "train_loss": running,
            "train_eval_loss": train_loss,
            "val_loss": val_loss,
            "codes_used": used,
            "perplexity": perplexity,
        }
        history.append(record)
        bar.set_postfix(train=f"{train_loss:.3f}", val=f"{val_loss:.3f}", codes=used)
        if val_loss < best[0]:
            best = (val_loss, step, copy.deepcopy(model.state_dict()))
            stale = 0
        else:
            stale += 1
        if val_loss - train_loss > config.memorisation_gap and not memorised:
            memorised = True
            warnings.warn(
                MemorisationWarning(
                    f"at step {step} the held-out inverse loss ({val_loss:.3f}) is "
                    f"{val_loss - train_loss:.2f} nats above the training loss "
                    f"({train_loss:.3f}): the encoder is memorising the trajectory (codes "
                    "act as time stamps, not agent states). Use more data, a stronger "
                    "bottleneck (fewer codes, higher kl_weight) or the tiles encoder."
                ),
                stacklevel=2,
            )
        if stale >= config.patience:
            break
    bar.close()
    model.load_state_dict(best[2])
    model.eval()
    return TrainResult(model=model, history=history, best_step=best[1], memorised=memorised)
