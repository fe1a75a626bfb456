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

import math
import os
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import gymnasium as gym
import numpy as np
import torch
from tqdm.auto import tqdm

from acstate_wrapper.data import (
    Trajectory,
    check_action_count,
    check_box_observations,
    eligible_steps,
)
from acstate_wrapper.nn.bottleneck import BottleneckConfig, codebook_stats
from acstate_wrapper.nn.device import check_device_name, resolve_device
from acstate_wrapper.nn.encoders import EncoderConfig, whole_frame_kind
from acstate_wrapper.nn.model import ACStateModel, ModelConfig
from acstate_wrapper.training.action_dependence import ActionDependence, action_dependence
from acstate_wrapper.training.encoder_choice import TileCheck
from acstate_wrapper.training.evaluation import (
    GATE_SETTLED,
    DiscoveryWarning,
    EarlyStopping,
    HeldOutProbe,
    MemorisationMonitor,
    MemorisationWarning,
    Plateau,
    TrainDiagnosis,
    at_chance,
    diagnose,
)
from acstate_wrapper.training.lumpability import LumpabilityReport, split_unlumpable
from acstate_wrapper.training.objectives import PairBatch, get_objective
from acstate_wrapper.training.pairs import PairSource
from acstate_wrapper.training.parsimony import (
    MERGE_TOLERANCE,
    MergeReport,
    merge_indistinguishable,
)
from acstate_wrapper.training.schedules import LinearRamp, SettleThenRate, UntilStep
from acstate_wrapper.training.weight_average import WeightAverage

__all__ = [
    "DiscoveryWarning",
    "MemorisationWarning",
    "RecordCallback",
    "TrainConfig",
    "TrainDiagnosis",
    "TrainResult",
    "Trainer",
    "train",
]


WEIGH_INPUTS = ("auto", "never", "restart", "always")
"""When ``TrainConfig.weigh_inputs`` weighs the encoder's inputs by their action dependence."""


def weighs_before_training(weigh_inputs: str, obs_shape: tuple[int, ...]) -> bool:
    """Whether ``weigh_inputs`` weighs the inputs of ``obs_shape`` before the first step:
    ``"always"``, or ``"auto"`` for a vector observation. A vector's elements are
    features of their own, so one the action never moves is exogenous as a whole; an
    image's agent moves across pixels, and a pixel's F follows how often the agent is
    there, so weights from the start split rarely seen cells (FrozenLakeOverlay, 16 codes
    for 11 states, session 16), and images wait for a warm-up at chance. Vector
    Ex-BMDPs with exogenous AR(1) dimensions (a 10-state line read as one number beside
    4 or 20 of them, 5,000 samples, seed 0): unweighted 96.40% and 79.97% held out on 53
    and 92 codes; weighted from the start 100.00% on 10 codes each
    (``benchmarks/results/NOTES.md``, session 31).

    Example:
        >>> weighs_before_training("auto", (11,)), weighs_before_training("auto", (48, 48, 3))
        (True, False)
    """
    return weigh_inputs == "always" or (weigh_inputs == "auto" and len(obs_shape) == 1)


RecordCallback = Callable[[dict[str, float]], None]
"""Called with each validation record (``step``, the losses, ``codes_used``,
``perplexity`` and, for a tile-token encoder, the gate's largest weight ``gate_weight``),
e.g. :class:`~acstate_wrapper.integrations.tensorboard.TensorBoardLogger`."""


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
            when quantization starts (a KL from the first step collapses the posterior
            before the inverse model has found any signal).
        commitment_weight: weight of the quantizer's commitment loss.
        quantize_after: the least fraction of ``steps`` trained without quantization
            (warm-up). The warm-up ends when the held-out loss has not fallen by
            ``warmup_tolerance`` nats for ``warmup_patience`` validations (and, for tile
            tokens, the selection gate has settled), at the latest at ``warmup_limit``;
            then the codebook starts from k-means on the learned features. The features
            must be finished by then: the encoder is frozen once quantizing (see
            ``finetune_lr``), and k-means on unfinished features merges states for good.
        warmup_limit: the largest fraction of ``steps`` spent warming up.
        warmup_patience: validations without improvement that end the warm-up.
        warmup_tolerance: the least fall of the held-out loss (nats) that counts as one.
        warmup_k: the largest horizon used during the warm-up, where short horizons give
            the strongest signal for finding the controlled features.
        warmup_average: the decay of the moving average of the weights over the warm-up
            (each step weighs ``1 - warmup_average``: about the last ``eval_every``
            steps at 0.99); the codebook starts from the averaged weights, whose features
            generalise better than one noisy step's (0: from the last weights; see
            :mod:`acstate_wrapper.training.weight_average`).
        weigh_inputs: when to weigh each input element by how much its change depends on
            the first action (an F statistic over the training part, see
            :mod:`acstate_wrapper.training.action_dependence`), so that the encoder starts
            out reading what the agent drives rather than the exogenous noise:
            ``"restart"`` when the warm-up restarts narrow (``narrow_restart``: the
            unweighted warm-up found nothing), ``"always"`` before the first step,
            ``"never"``; ``"auto"`` (the default): before the first step for vector
            observations, at the narrow restart for the others
            (:func:`weighs_before_training`). Measured on seed 0 before the first step
            (``benchmarks/results/NOTES.md``): NineMaze, ResetMaze and the arm as before
            or better, but FrozenLakeOverlay split its states further (16 codes for 11,
            against 12), so the weights of images wait for a warm-up at chance.
        narrow_restart: when the warm-up ends with a held-out loss still at chance (the
            self-diagnosis' threshold), restart it once, narrow: from the initial
            weights, on one-step pairs only and without bottleneck noise, where a small
            agent under large moving distractors, or the right tile among many, gives
            the strongest gradient, and with the inputs weighed by their action
            dependence (``weigh_inputs="auto"`` or ``"restart"``). The codebook starts
            once that loss has left chance and stopped falling; then training goes on as usual. The
            warm-up's fractions and ``steps`` count again from the restart, so a run can
            take up to ``warmup_limit`` x ``steps`` more steps.
        short_k_fraction: once quantizing, the fraction of each batch still drawn with
            ``k <= warmup_k``. Long horizons alone barely penalise merging two
            neighbouring states, so as the KL grows the codes of neighbours would merge;
            short ones keep every state the actions can tell apart.
        settle: fraction of ``steps``, from the start of quantization, during which the
            encoder is frozen while the inverse head adapts to the codes and to horizons
            up to ``max_k`` (the head's first large gradients would otherwise push
            features across code boundaries and merge states for good).
        finetune_lr: the encoder's learning rate once quantizing, as a fraction of
            ``lr``: codes stay put while the KL and the long horizons refine them.
        merge_tolerance: codes closer than this many noise standard deviations of the
            Gaussian bottleneck are merged at every validation (they carry nothing the
            inverse model can tell apart).
        capacity_tolerance: the held-out inverse loss (at short horizons) that
            quantizing the features may cost, as a fraction of the chance loss
            ``log(n_actions)``: the codebook starts at ``bottleneck.n_codes`` codes and
            doubles while it costs more (capacity follows the data).
        grow_codebook: let the codebook grow so (False: exactly ``bottleneck.n_codes``,
            as in experiments that give a model fewer codes than states on purpose).
        parsimony_tolerance: after training, a code merges into one it shares contexts
            with when reporting it as that code raises the held-out inverse loss by at
            most this fraction of the touched pairs' action information (see
            :mod:`acstate_wrapper.training.parsimony`).
        merge_codes: run that final merge test (objectives with an inverse model).
        lumpability: then undo the merges whose codes lead elsewhere under some action on
            counted transitions (see :mod:`acstate_wrapper.training.lumpability`): the
            inverse loss tells rarely seen neighbours apart by little, their successors
            plainly; and join the fringe codes, too rarely seen for the merge test, that
            take a negligible share of every transition into another code's state (alone,
            or as a run that a lasting noise value leaves while the agent moves).
            False keeps the inverse criterion alone (AC-State as published).
        restart_until: fraction of ``steps`` during which dead codes are restarted on
            random features (0: never; restarts late in training split states).
        val_fraction: the fraction of the trajectory held out for validation.
        val_blocks: the validation part is the last ``val_fraction`` of each of this many
            equal time blocks (1: the end of the trajectory; see
            :meth:`~acstate_wrapper.data.Trajectory.split`).
        eval_every: steps between validations.
        patience: validations without improvement before stopping (counted once
            quantization is on).
        memorisation_gap: held-out minus training loss (nats) that triggers a warning.
        seed: seeds torch and the pair sampler.
        num_threads: torch CPU threads; None uses :func:`default_num_threads`.
        device: ``"auto"`` (CUDA, then MPS, then CPU), ``"cpu"``, ``"cuda"``,
            ``"cuda:N"`` or ``"mps"``; the trained model is returned on it.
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
    quantize_after: float = 0.2
    warmup_limit: float = 0.6
    warmup_patience: int = 3
    warmup_tolerance: float = 0.01
    warmup_k: int = 4
    warmup_average: float = 0.99
    weigh_inputs: str = "auto"
    narrow_restart: bool = True
    short_k_fraction: float = 0.5
    settle: float = 0.05
    finetune_lr: float = 0.0
    merge_tolerance: float = 0.5
    capacity_tolerance: float = 0.015
    grow_codebook: bool = True
    parsimony_tolerance: float = MERGE_TOLERANCE
    merge_codes: bool = True
    lumpability: bool = True
    restart_until: float = 0.0
    val_fraction: float = 0.2
    val_blocks: int = 1
    eval_every: int = 100
    patience: int = 8
    memorisation_gap: float = 0.5
    seed: int = 0
    num_threads: int | None = None
    device: str = "auto"
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    bottleneck: BottleneckConfig = field(default_factory=BottleneckConfig)

    def __post_init__(self) -> None:
        """Refuse settings that cannot train (``steps=0``, ``max_k=0``, ``n_codes=0``, ...)
        with a ValueError or TypeError naming the field, before any data is touched."""
        from exo_envs.validation import check_choice, check_float, check_int

        get_objective(self.objective)
        for name, low in (("max_k", 1), ("steps", 1), ("batch_size", 1), ("warmup_k", 1)):
            check_int(getattr(self, name), name, low)
        for name in ("val_blocks", "eval_every", "patience", "warmup_patience"):
            check_int(getattr(self, name), name, 1)
        check_int(self.seed, "seed", 0)
        if self.num_threads is not None:
            check_int(self.num_threads, "num_threads", 1)
        check_device_name(self.device)
        for name in (
            "lr",
            "kl_weight",
            "commitment_weight",
            "finetune_lr",
            "merge_tolerance",
            "capacity_tolerance",
            "parsimony_tolerance",
            "warmup_tolerance",
        ):
            check_float(getattr(self, name), name, 0.0)
        for name in (
            "kl_warmup",
            "quantize_after",
            "warmup_limit",
            "warmup_average",
            "short_k_fraction",
            "settle",
        ):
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
        check_choice(self.weigh_inputs, "weigh_inputs", WEIGH_INPUTS)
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
    diagnosis: TrainDiagnosis | None = None
    """What says, without ground truth, that the codes are not to be trusted."""
    codebook_size: int = 0
    """Codes the codebook grew to (see ``TrainConfig.capacity_tolerance``)."""
    merge: MergeReport | None = None
    """Codes before and after the final merge test, or None where it did not run."""
    lumpability: LumpabilityReport | None = None
    """Codes before and after undoing the merges that counted transitions contradict
    (``TrainConfig.lumpability``, after the merge test), or None where that did not run."""
    restarted_at: int | None = None
    """The step at which the warm-up, still at chance, restarted narrow
    (``TrainConfig.narrow_restart``), or None."""
    action_dependence: ActionDependence | None = None
    """How much each input element's change depends on the action, which weighs the
    encoder's inputs (``TrainConfig.weigh_inputs``), or None where it did not."""
    tile_check: TileCheck | None = None
    """Where the action acts, tile by tile, when the observation's shape made the ``"auto"``
    encoder the tile-token one; the whole-frame encoder trained where the check found
    the action acting in several tiles (see :mod:`~acstate_wrapper.training.encoder_choice`).
    None where the shape did not ask."""


SETTLED_VALIDATIONS = 2
"""Validations without a fall of ``warmup_tolerance`` in the held-out loss before the
final merge test runs (see :mod:`acstate_wrapper.training.parsimony`)."""
MERGE_AFTER_VALIDATIONS = 10
"""Validations while quantizing after which the final merge test runs even if the held-out
loss still falls slowly: a head trained that long tells states apart (the default house,
20,000 samples, still gained at step 3,000 after 20 validations, and without the merge
test kept 102 codes, one per viewpoint and elevation); a short refit does not (a
17-cell corridor refit for 150 steps merged 3 cells)."""
CODEBOOK_SAMPLE = 16_384
"""Training steps (evenly spaced) whose features start the codebook."""
MAX_CODES = 4096
"""The largest codebook the trainer grows to."""
STEPS_PER_CODE = 8
"""The codebook grows to at most one code per this many clustered steps."""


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


def training_threads(config: TrainConfig) -> int:
    """The torch CPU threads a run with ``config`` trains on: ``num_threads``, else
    :func:`default_num_threads`."""
    return config.num_threads or default_num_threads()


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


def _optimiser(model: ACStateModel, lr: float) -> torch.optim.Adam:
    """Adam with the encoder and Gaussian bottleneck in group 0 (their rate changes once
    quantizing, see :class:`TrainConfig`) and the inverse head in group 1.

    ``foreach=True`` on every device: torch picks it by itself only for CUDA tensors,
    and on the CPU its update is the per-tensor loop's to the bit (checked on the
    trainer's parameters and codes) at a fraction of the loop's overhead.
    """
    encoder = [*model.encoder.parameters(), *model.gaussian.parameters()]
    ids = {id(p) for p in encoder}
    rest = [p for p in model.parameters() if id(p) not in ids]
    return torch.optim.Adam([{"params": encoder}, {"params": rest}], lr=lr, foreach=True)


def _check_trajectory(trajectory: Trajectory, config: TrainConfig) -> None:
    check_action_count(trajectory.n_actions, "training")
    if len(trajectory) < config.max_k + 1:
        raise ValueError(
            f"the trajectory has {len(trajectory)} steps, fewer than max_k + 1 = "
            f"{config.max_k + 1}; collect more steps or lower max_k"
        )
    observations = trajectory.observations
    if observations.dtype.kind not in "biuf":
        raise TypeError(
            f"training needs numeric observations, got dtype {observations.dtype} (a Dict, "
            "Tuple or Text observation space recorded as Python objects?); wrap the env so "
            "that its observation space is a Box (see acstate_wrapper.data."
            "check_box_observations)"
        )
    if observations.ndim < 2:
        raise ValueError(
            f"training needs an array per observation, got one scalar per step (shape "
            f"{observations.shape}); one-hot a state index (gymnasium.wrappers."
            "FlattenObservation) or give the observations shape (n, 1)"
        )
    if observations.dtype.kind == "f" and not np.isfinite(observations).all():
        raise ValueError(
            "the trajectory's observations contain NaN or inf; clean them before training "
            "(an encoder trained on them would be garbage)"
        )


class Trainer:
    """One training run, phase by phase (see the module docstring and :class:`TrainConfig`).

    * **warm-up**: the encoder learns without quantization from short horizons; the tile
      selection gate follows the tiles' held-out losses;
    * **codebook start**: k-means on the learned features (of the warm-up's weights
      averaged over its last steps), once the warm-up has passed and the gate has
      settled (:meth:`_warm_up_done`);
    * **settle**: the encoder is frozen while the inverse head adapts to the codes;
    * **refine**: the KL weight ramps up, horizons reach ``max_k``, close codes merge at
      each validation, early stopping keeps the best checkpoint and the memorisation
      monitor compares held-out and training losses.
    """

    def __init__(
        self,
        trajectory: Trajectory,
        config: TrainConfig,
        observation_space: gym.spaces.Space | None = None,
        model: ACStateModel | None = None,
        callbacks: Sequence[RecordCallback] = (),
    ) -> None:
        self.callbacks = tuple(callbacks)
        self.config = config = for_objective(config)
        self.objective = get_objective(config.objective)
        if observation_space is not None:
            check_box_observations(observation_space, "training")
        _check_trajectory(trajectory, config)
        train_part, val_part = trajectory.split(config.val_fraction, config.val_blocks)
        eligible_steps(train_part)
        eligible_steps(val_part)
        torch.set_num_threads(training_threads(config))
        torch.manual_seed(config.seed)
        self.rng = np.random.default_rng(config.seed)
        fresh = model is None
        if model is None:
            model = ACStateModel(model_config_for(trajectory, config, observation_space))
        elif model.config.obs_shape != trajectory.obs_shape:
            raise ValueError(
                f"warm-start model expects observations {model.config.obs_shape}, the "
                f"trajectory has {trajectory.obs_shape}"
            )
        self._attach(model, train_part, val_part)
        self.tile_check: TileCheck | None = None
        if fresh and config.encoder.kind == "auto" and self.model.tokenised:
            self._check_tiles(trajectory, observation_space)
        model = self.model
        self.val_part = val_part
        self.action_dependence: ActionDependence | None = None
        if fresh:
            model.encoder.fit_statistics(
                self.train_pairs.spread_sample(), self.train_pairs.prepared
            )
            if weighs_before_training(config.weigh_inputs, trajectory.obs_shape):
                self._weigh_inputs()
        self.n_eval = min(2048, max(256, len(eligible_steps(val_part))))
        self.narrow = False  # warming up on one-step pairs without the bottleneck's noise
        self.restarted_at: int | None = None
        self.average: WeightAverage | None = None  # of the warm-up's weights, from its start
        self._build_probes()
        self.warmup = Plateau(config.warmup_patience, config.warmup_tolerance)
        self.settled = Plateau(SETTLED_VALIDATIONS, config.warmup_tolerance)
        self.stopping = EarlyStopping(model, config.patience)
        self.memorisation = MemorisationMonitor(config.memorisation_gap)
        self.restarts = UntilStep(config.restart_until * config.steps)
        self.history: list[dict[str, float]] = []
        self.running_loss = 0.0
        self._quantizing_from(0)  # a warm-started model is quantizing already

    def _attach(self, model: ACStateModel, train_part: Trajectory, val_part: Trajectory) -> None:
        """Train ``model``: on the run's device, with its optimiser and pair sources."""
        self.model = model.to(resolve_device(self.config.device)).train()
        self.optimiser = _optimiser(model, self.config.lr)
        cache = not self.objective.reads_observations
        self.train_pairs = PairSource(train_part, model, cache)
        self.val_pairs = PairSource(val_part, model, cache)
        self._dependence: ActionDependence | None = None  # of this encoder's inputs

    def _input_dependence(self) -> ActionDependence:
        """The action dependence of the encoder's prepared inputs over the training part at
        the warm-up's horizons, computed once per encoder (the tile check and the input
        weights read the same statistic)."""
        if self._dependence is None:
            pairs = self.train_pairs
            self._dependence = action_dependence(
                pairs.part, pairs.prepared_rows, self.config.warmup_k
            )
        return self._dependence

    def _check_tiles(
        self, trajectory: Trajectory, observation_space: gym.spaces.Space | None
    ) -> None:
        """Keep the tile-token encoder that the shape chose only where the action acts in
        one tile, else train the whole-frame encoder from the same seed
        (:mod:`acstate_wrapper.training.encoder_choice`)."""
        config, pairs = self.config, self.train_pairs
        self.tile_check = TileCheck.of(self._input_dependence())
        if self.tile_check.keeps_tiles:
            return
        encoder = replace(config.encoder, kind=whole_frame_kind(trajectory.obs_shape))
        torch.manual_seed(config.seed)
        model = ACStateModel(
            model_config_for(trajectory, replace(config, encoder=encoder), observation_space)
        )
        self._attach(model, pairs.part, self.val_pairs.part)

    def _weigh_inputs(self) -> None:
        """Weigh the encoder's inputs by their action dependence at the warm-up's horizons."""
        self.action_dependence = self._input_dependence()
        self.model.encoder.weigh_inputs(self.action_dependence.weights())

    def _build_probes(self) -> None:
        """The fixed held-out and training pairs scored at each validation (the same
        pairs each time they are built: their seeds are fixed)."""
        config = self.config
        self.val_probe = HeldOutProbe(
            self.val_pairs, config.max_k, self.n_eval, config.seed + 1, self._warm_up_k
        )
        self.train_probe = HeldOutProbe(
            self.train_pairs, config.max_k, self.n_eval, config.seed + 2
        )

    # ------------------------------------------------------------ schedules
    def _quantizing_from(self, step: int) -> None:
        """The schedules that start with the codebook: the KL ramp and the encoder's rate."""
        config = self.config
        self.kl_ramp = LinearRamp(step, config.kl_warmup * config.steps)
        self.encoder_lr = SettleThenRate(
            step, config.settle * config.steps, config.lr * config.finetune_lr
        )

    @property
    def quantizing(self) -> bool:
        return bool(self.model.quantizer.initialised)

    @property
    def _warm_up_k(self) -> int:
        """The warm-up's largest horizon: 1 while narrow (see ``narrow_restart``)."""
        return 1 if self.narrow else self.config.warmup_k

    @property
    def clock(self) -> int:
        """The step the warm-up's fractions and the step budget count from: 0, or the
        narrow restart's."""
        return self.restarted_at or 0

    @property
    def last_step(self) -> int:
        """The run's last step: ``steps`` after the warm-up's clock."""
        return self.clock + self.config.steps

    # ------------------------------------------------------------ the loop
    def run(self, progress: bool = True) -> TrainResult:
        """Train until :attr:`last_step` or early stopping; return the best checkpoint."""
        config = self.config
        bar = tqdm(total=config.steps, desc="training", disable=not progress, leave=False)
        step = 0
        while step < self.last_step:
            step += 1
            bar.total = self.last_step  # a narrow restart moves it
            bar.update()
            self._begin_step(step)
            self._gradient_step(step)
            if step % config.eval_every and step != self.last_step:
                continue
            if not self.quantizing:
                if self.model.tokenised:
                    self.model.encoder.point_gate(self.val_probe.token_losses(self.model))
                self.warmup.update(self._warm_up_loss())
                continue
            record = self._validate(step)
            bar.set_postfix(
                train=f"{record['train_eval_loss']:.3f}",
                val=f"{record['val_loss']:.3f}",
                codes=record["codes_used"],
            )
            if self.stopping.should_stop:
                break
        bar.close()
        self.stopping.restore_best(self.model)
        merge = self._merge_indistinguishable()
        lumpability = self._split_unlumpable(merge)
        diagnosis = self._diagnose()
        self.model.eval()
        return TrainResult(
            model=self.model,
            history=self.history,
            best_step=self.stopping.best_step,
            memorised=self.memorisation.memorised,
            diagnosis=diagnosis,
            codebook_size=self.model.n_codes,
            merge=merge,
            lumpability=lumpability,
            restarted_at=self.restarted_at,
            action_dependence=self.action_dependence,
            tile_check=self.tile_check,
        )

    @property
    def _trains_inverse(self) -> bool:
        return self.objective.main_loss == "inverse"

    def _merge_indistinguishable(self) -> MergeReport | None:
        """Parsimony: merge the codes the inverse model cannot tell apart on held-out data
        (on training data for codes the held-out part never shows)."""
        config = self.config
        if not (config.merge_codes and self._trains_inverse and self.quantizing):
            return None
        if not self.settled.plateaued and len(self.history) < MERGE_AFTER_VALIDATIONS:
            return None  # the head was still learning: see MERGE_AFTER_VALIDATIONS
        return merge_indistinguishable(
            self.model,
            self.val_part,
            config.max_k,
            config.warmup_k,
            config.parsimony_tolerance,
            training=self.train_pairs.part,
        )

    def _split_unlumpable(self, merge: MergeReport | None) -> LumpabilityReport | None:
        """Undo the final merge test's merges whose codes lead elsewhere under some
        action, counted on both parts (see :mod:`acstate_wrapper.training.lumpability`)."""
        if merge is None or not self.config.lumpability:
            return None
        return split_unlumpable(self.model, [self.val_part, self.train_pairs.part])

    def _diagnose(self) -> TrainDiagnosis:
        """Check the trained codes without ground truth; warn about each problem."""
        diagnosis = diagnose(
            self.model,
            self.train_pairs,
            self.val_probe,
            self.memorisation.memorised,
            trains_inverse=self._trains_inverse,
        )
        for kind, problem in diagnosis.problems_by_kind.items():
            if kind != "memorised":  # the memorisation monitor has warned already
                warnings.warn(DiscoveryWarning(problem), stacklevel=4)
        return diagnosis

    def _begin_step(self, step: int) -> None:
        """Restart window, codebook start and the encoder's learning rate at ``step``."""
        self.model.quantizer.restarts_enabled = self.restarts(step)
        if not self.quantizing and self._warm_up_done(step):
            self._end_warm_up_phase(step)
        if self.quantizing:
            self.optimiser.param_groups[0]["lr"] = self.encoder_lr(step)

    def _warm_up_loss(self) -> float:
        """The held-out loss the warm-up watches: the inverse loss at the warm-up's own
        short horizons, or a baseline's main loss."""
        if self._trains_inverse:
            return self.val_probe.short_inverse_loss(self.model)
        return self.val_probe.loss(self.model, self.objective)[0]

    def _warm_up_done(self, step: int) -> bool:
        """The warm-up phase ends once ``quantize_after`` has passed, the held-out loss has
        stopped falling and, for tile tokens, the selection gate has settled on one tile
        (weight above ``GATE_SETTLED``); at the latest at ``warmup_limit``. A narrow
        phase ends as soon as its loss has left chance and stopped falling."""
        config = self.config
        elapsed = step - self.clock
        if not self.narrow and elapsed <= config.quantize_after * config.steps:
            return False
        if elapsed >= config.warmup_limit * config.steps:
            return True
        if self.narrow:  # ends as soon as it has left chance and stopped falling
            return self.warmup.plateaued and not self._warm_up_at_chance()
        gate = self.model.encoder.token_weights().max() if self.model.tokenised else None
        if gate is not None and float(gate) <= GATE_SETTLED:
            return False
        return self.warmup.plateaued

    def _warm_up_at_chance(self) -> bool:
        """Whether the warm-up's best held-out inverse loss is at chance by the
        self-diagnosis' own measure (:func:`~acstate_wrapper.training.evaluation.at_chance`)."""
        return at_chance(self.warmup.best, math.log(self.model.config.n_actions))

    def _end_warm_up_phase(self, step: int) -> None:
        """Start the codebook, unless the warm-up is at chance and may restart narrow
        (``narrow_restart``). After a narrow warm-up, ``warmup_k`` and the noise are back
        before the codebook starts (its size is chosen at the usual horizons)."""
        config = self.config
        may_restart = config.narrow_restart and self._trains_inverse and not self.narrow
        if may_restart and self._warm_up_at_chance():
            self.restarted_at = step
            self._reinitialise()
            weighs = config.weigh_inputs in ("restart", "auto")
            if weighs and self.action_dependence is None:  # the stronger prior, now needed
                self._weigh_inputs()
            self._set_narrow(True)
            return
        if self.narrow:
            self._set_narrow(False)
        self._start_codebook()
        self._quantizing_from(step)

    @torch.no_grad()
    def _reinitialise(self) -> None:
        """The initial weights again (drawn anew from the run's seed) and a fresh
        optimiser; buffers (the input statistics, a tile gate) stay. Weights trained at
        chance start the narrow warm-up badly: on MiniGridEmpty8x8Overlay, seed 0, it then
        memorised (held-out one-step loss up to 3.5 nats), from fresh weights it left
        chance (1.03 nats)."""
        torch.manual_seed(self.config.seed)
        fresh = dict(ACStateModel(self.model.config).named_parameters())
        for name, parameter in self.model.named_parameters():
            parameter.copy_(fresh[name])
        self.optimiser = _optimiser(self.model, self.config.lr)
        self.average = None

    def _set_narrow(self, narrow: bool) -> None:
        """Enter or leave the narrow warm-up: its horizons, probes and plateau."""
        self.narrow = narrow
        self.model.gaussian.noise_enabled = not narrow
        self.warmup = Plateau(self.config.warmup_patience, self.config.warmup_tolerance)
        self._build_probes()

    @torch.no_grad()
    def _start_codebook(self) -> None:
        """Start the codebook from k-means on the features of evenly spaced steps, read
        with the warm-up's averaged weights (``warmup_average``), doubling its size while
        quantizing costs more held-out inverse loss than ``capacity_tolerance`` allows (at
        most :data:`MAX_CODES`, and one code per :data:`STEPS_PER_CODE` steps clustered).
        Then, if the encoder stays frozen, cache its output."""
        model, config = self.model, self.config
        if self.average is not None:
            self.average.copy_to(model)
        features = self._spread_features()
        limit = max(model.n_codes, min(MAX_CODES, len(features) // STEPS_PER_CODE))
        tolerance = config.capacity_tolerance * math.log(model.config.n_actions)
        continuous = self.val_probe.short_inverse_loss(model) if self._trains_inverse else 0.0
        model.quantizer.initialise(features)
        grows = config.grow_codebook and self._trains_inverse and hasattr(model.quantizer, "merge")
        while grows and 2 * model.n_codes <= limit:
            if self.val_probe.short_inverse_loss(model) - continuous <= tolerance:
                break
            model.resize_codebook(2 * model.n_codes)
            model.quantizer.initialise(features)
        self.stopping = EarlyStopping(model, config.patience)  # the codebook's new shape
        if config.finetune_lr == 0:
            self.train_pairs.freeze(model)
            self.val_pairs.freeze(model)
            self._build_probes()

    @torch.no_grad()
    def _spread_features(self, chunk: int = 1024) -> torch.Tensor:
        """Gaussian means of up to :data:`CODEBOOK_SAMPLE` evenly spaced training steps,
        from raw observations (a CNN reads its cached contiguous inputs and channels-last
        raw frames with differences of 1e-8, which k-means would carry on)."""
        model = self.model
        steps = self.train_pairs.spread_steps(CODEBOOK_SAMPLE)
        observations = self.train_pairs.part.observations
        model.eval()
        batches = (
            torch.from_numpy(observations[steps[i : i + chunk]]).to(model.device)
            for i in range(0, len(steps), chunk)
        )
        features = torch.cat([model.features(batch) for batch in batches])
        model.train()
        return features

    def _batch(self) -> PairBatch:
        """Pairs with ``k <= warmup_k`` while warming up (their inverse signal is the
        strongest; ``k = 1`` while narrow); once quantizing, ``short_k_fraction`` of them
        still are, the rest reach ``max_k``."""
        config = self.config
        n_short = config.batch_size
        if self.quantizing:
            n_short = round(config.batch_size * config.short_k_fraction)
        short_k = min(config.max_k, self._warm_up_k)
        return self.train_pairs.mixed_horizons(
            config.batch_size, n_short, short_k, config.max_k, self.rng
        )

    def _gradient_step(self, step: int) -> None:
        config = self.config
        terms = self.objective(self.model, self._batch())
        kl_weight = config.kl_weight * (self.kl_ramp(step) if self.quantizing else 0.0)
        loss = (
            sum(value for name, value in terms.items() if name not in ("kl", "commitment"))
            + kl_weight * terms["kl"]
            + config.commitment_weight * terms["commitment"]
        )
        if not torch.isfinite(loss):
            raise FloatingPointError(
                f"the training loss became {float(loss)} at step {step}; lower the learning "
                f"rate (now {config.lr}) or check the observations for NaN/inf"
            )
        self.optimiser.zero_grad(set_to_none=True)
        loss.backward()
        self.optimiser.step()
        if not self.quantizing and config.warmup_average > 0:
            if self.average is None:
                self.average = WeightAverage(self.model, config.warmup_average)
            else:
                self.average.update()
        main = float(terms[self.objective.main_loss].detach())
        self.running_loss = 0.9 * self.running_loss + 0.1 * main if step > 1 else main

    def _validate(self, step: int) -> dict[str, float]:
        """Merge close codes, score both parts, update early stopping and the monitor."""
        model, config = self.model, self.config
        noise_std = float(self.val_probe.noise_std(model))
        model.quantizer.merge_close(config.merge_tolerance * noise_std)
        val_loss, codes = self.val_probe.loss(model, self.objective)
        train_loss, _ = self.train_probe.loss(model, self.objective)
        used, perplexity = codebook_stats(codes, model.n_codes)
        record = {
            "step": step,
            "train_loss": self.running_loss,
            "train_eval_loss": train_loss,
            "val_loss": val_loss,
            "codes_used": used,
            "perplexity": perplexity,
        }
        self.history.append(record)
        self.stopping.update(model, step, val_loss)
        self.settled.update(val_loss)
        self.memorisation.check(step, val_loss, train_loss)
        if self.callbacks:
            logged = dict(record)
            if model.tokenised:  # whether the tile gate has settled on one tile
                logged["gate_weight"] = float(model.encoder.token_weights().detach().max())
            for callback in self.callbacks:
                callback(logged)
        return record


def train(
    trajectory: Trajectory,
    config: TrainConfig | None = None,
    observation_space: gym.spaces.Space | None = None,
    progress: bool = True,
    model: ACStateModel | None = None,
    callbacks: Sequence[RecordCallback] = (),
) -> TrainResult:
    """Fit an AC-State encoder to ``trajectory``; see the module docstring.

    Args:
        trajectory: one long trajectory (see :mod:`acstate_wrapper.data`).
        config: training settings; the defaults work on the built-in environments.
        observation_space: the env's space, for the scaling bounds (optional).
        progress: show a progress bar with train/validation loss and codes used.
        model: continue from this model (warm start) instead of a fresh one.
        callbacks: each is called with every validation record (see :data:`RecordCallback`).
    """
    trainer = Trainer(trajectory, config or TrainConfig(), observation_space, model, callbacks)
    return trainer.run(progress)
