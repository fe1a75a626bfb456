"""What the jobs measured, and the Markdown reports they write.

:class:`DiscoveryReport` (``acstate discover``) and :class:`ExploreReport`
(``acstate explore``) hold a run's figures; :func:`discovery_markdown` and
:func:`exploration_markdown` render them through one writer, :func:`markdown_document`.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

from acstate_wrapper.metrics import DiscoveryMetrics
from acstate_wrapper.training.trainer import training_threads

if TYPE_CHECKING:
    from acstate_wrapper.jobs.planning_trials import PlanningResult


RECORDED_PACKAGES = ("acstate", "torch", "gymnasium", "numpy", "stable-baselines3")


def package_versions() -> dict[str, str | None]:
    """Installed versions of the packages a run's figures depend on (None: not installed)."""
    from importlib import metadata

    versions: dict[str, str | None] = {}
    for name in RECORDED_PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def run_record(config: Any) -> dict[str, Any]:
    """What reproduces a run besides the env and seed: every training setting (a
    :class:`~acstate_wrapper.training.TrainConfig` as a dict), the torch CPU threads it
    trained with and the package versions.

    The thread count belongs here because torch's CPU kernels sum in an order that
    depends on it: one seed with another count gives other codes (DistractorArmSmall,
    seed 2: 99.87% held out with one thread, 99.63% with two).
    """
    return {
        "train_config": asdict(config),
        "torch_threads": training_threads(config),
        "versions": package_versions(),
    }


def markdown_document(lines: list[str], figures: tuple[str, ...] | list[str] = ()) -> str:
    """``lines`` then one image link per figure file, as one Markdown document."""
    return "\n".join([*lines, *[f"![{name}]({name})" for name in figures], ""])


@dataclass
class DiscoveryReport:
    """What a discovery run measured, with the time each phase took (seconds)."""

    env_id: str
    env_kwargs: dict[str, Any]
    samples: int
    seed: int
    metrics: DiscoveryMetrics | None
    """Held-out metrics; None when the env reports no ``info["endo_state"]``."""
    train_metrics: DiscoveryMetrics | None
    timings: dict[str, float]
    best_step: int
    memorised: bool
    objective: str = "acstate"
    history: list[dict[str, float]] = field(default_factory=list)
    run: dict[str, Any] = field(default_factory=dict)
    """:func:`run_record`: the full training configuration and the package versions."""
    diagnosis: dict[str, Any] = field(default_factory=dict)
    """:class:`~acstate_wrapper.training.evaluation.TrainDiagnosis` as a dict, with its
    ``problems``: what says, without ground truth, that the codes are not to be trusted."""
    exo: dict[str, float] = field(default_factory=dict)
    """:func:`~acstate_wrapper.metrics.exo_noise_figures` of the held-out codes where
    both trajectories record one categorical ``info["exo_state"]`` per step (the
    house's camera elevation); empty otherwise."""
    codebook: dict[str, Any] = field(default_factory=dict)
    """The capacity chosen from the data: ``size`` (codes the codebook grew to) and
    ``codes_before_merge`` / ``codes_after_merge`` (the final merge test's; with
    ``merge_bound_reached``, whether its bound on the merges' total loss stopped it) and
    ``codes_after_lumpability`` (after undoing the merges counted transitions contradict
    and joining fringe codes, ``fringe_codes_joined`` of them)."""
    reseed: bool = True
    """Whether parts of each collected run started from seeds of their own
    (:func:`~acstate_wrapper.data.collect_random`); False for a dataset."""
    warm_up_restarted_at: int | None = None
    """The step at which the warm-up, still at chance, restarted narrow
    (``TrainConfig.narrow_restart``); None where it did not."""
    encoder: dict[str, Any] = field(default_factory=dict)
    """The encoder trained: ``kind`` (``"mlp"``, ``"cnn"`` or ``"tiles"``) and, where the
    observation's shape could be a row of tiles, ``action_dependent_per_tile`` (see
    :mod:`~acstate_wrapper.training.encoder_choice`)."""
    inputs: dict[str, float] = field(default_factory=dict)
    """How the encoder's inputs were weighed by their action dependence
    (``TrainConfig.weigh_inputs``): ``action_dependent_share`` (the share of input
    elements whose change depends on the action), ``critical_f`` and ``largest_f``;
    empty where they were not."""

    def as_dict(self) -> dict[str, Any]:
        data = asdict(self)
        for name in ("metrics", "train_metrics"):
            metrics = getattr(self, name)
            data[name] = None if metrics is None else metrics.as_dict()
        return data

    def table(self) -> str:
        """A short Markdown table of the held-out figures."""
        m = self.metrics
        if m is None:
            return (
                "No ground truth: the env reports no `info['endo_state']`, so the codes "
                "were trained and saved but cannot be scored "
                f"({sum(self.timings.values()):.1f} s)."
            )
        rows = [
            ("endo-state accuracy (held-out)", f"{100 * m.accuracy:.2f}%"),
            ("reverse purity (held-out)", f"{100 * m.reverse_purity:.2f}%"),
            ("state parsimony", f"{m.parsimony:.3f}"),
            ("dynamics difference error", f"{m.dynamics_error:.2f}%"),
            ("states explored / codes used", f"{m.states_explored} / {m.codes_used}"),
            (f"wall-clock ({' + '.join(self.timings)})", f"{sum(self.timings.values()):.1f} s"),
        ]
        lines = ["| metric | value |", "| --- | --- |"]
        lines += [f"| {name} | {value} |" for name, value in rows]
        return "\n".join(lines)


def discovery_markdown(
    report: DiscoveryReport, mapped_codes: int, figures: tuple[str, ...] | list[str] = ()
) -> str:
    """A discovery run's figures as Markdown (held-out table, training-block comparison)."""
    lines = [
        f"# Latent-state discovery on `{report.env_id}`, objective `{report.objective}`",
        "",
        f"kwargs `{json.dumps(report.env_kwargs)}`, {report.samples} random-policy samples, seed "
        f"{report.seed}; metrics on a held-out trajectory (fresh noise, another time block).",
        "",
        report.table(),
        "",
    ]
    train = report.train_metrics
    lines += [
        (
            ""
            if train is None
            else f"Training-block accuracy {100 * train.accuracy:.2f}% (for comparison); "
        )
        + f"best checkpoint at step {report.best_step}; memorisation warning: "
        f"{report.memorised}; {mapped_codes} codes mapped to states.",
        "",
    ]
    if report.codebook:
        book = report.codebook
        merged = (
            ""
            if book.get("codes_after_merge") is None
            else f"; merging the codes the inverse model cannot tell apart took the codes "
            f"in use from {book['codes_before_merge']} to {book['codes_after_merge']}"
        )
        if book.get("codes_after_lumpability") is not None:
            merged += (
                ", and undoing the merges their counted transitions contradict left "
                f"{book['codes_after_lumpability']}"
            )
            if book.get("fringe_codes_joined"):
                merged += (
                    f" (after joining {book['fringe_codes_joined']} fringe codes: codes, alone "
                    "or in runs, that every move from the other codes entered by a "
                    "negligible share)"
                )
        if book.get("merge_bound_reached"):
            merged += (
                "; the merging stopped at its bound on what all merges together may raise "
                "the held-out inverse loss"
            )
        lines += [f"Codebook of {book['size']} codes (grown to fit the data){merged}.", ""]
    lines += encoder_lines(report.encoder) + warm_up_lines(report.warm_up_restarted_at)
    lines += inputs_lines(report.inputs)
    problems = report.diagnosis.get("problems", [])
    figures_line = diagnosis_figures(report.diagnosis)
    lines += [
        "**Self-diagnosis** (no ground truth used): "
        + ("; ".join(problems) or "no problem found")
        + ".",
        "",
        *([figures_line, ""] if figures_line else []),
    ]
    if "markov" in report.diagnosis:
        lines += [f"**Markov check:** {report.diagnosis['markov']['message']}", ""]
    return markdown_document(lines, figures)


def encoder_lines(encoder: dict[str, Any]) -> list[str]:
    """What the report says about an encoder that the data chose (nothing otherwise)."""
    per_tile = encoder.get("action_dependent_per_tile")
    if per_tile is None:
        return []
    counts = ", ".join(str(n) for n in per_tile)
    if encoder["kind"] == "tiles":
        verdict = "the encoder codes the tile the inverse model selects (`tiles`)"
    else:
        verdict = f"the encoder reads the frame whole (`{encoder['kind']}`)"
    return [
        f"The observation is {len(per_tile)} square tiles wide; input elements whose "
        f"change depends on the action, per tile: {counts}, so {verdict}.",
        "",
    ]


def warm_up_lines(restarted_at: int | None) -> list[str]:
    """What the report says about a warm-up that restarted narrow (nothing otherwise)."""
    if restarted_at is None:
        return []
    return [
        f"The warm-up's held-out inverse loss was still at chance at step {restarted_at}, "
        "so it restarted from the initial weights on one-step pairs without the "
        "bottleneck's noise (`narrow_restart`).",
        "",
    ]


def inputs_lines(inputs: dict[str, float]) -> list[str]:
    """What the report says about the encoder's input weights (nothing where unweighed)."""
    if not inputs:
        return []
    share = inputs["action_dependent_share"]
    if share == 0:
        return [
            "No input element's change depends on the action by the F test, so the "
            "encoder reads every element at full weight.",
            "",
        ]
    return [
        f"{100 * share:.1f}% of the encoder's input elements change with the action "
        f"(F above {inputs['critical_f']:.1f}, the largest {inputs['largest_f']:.1f}); the "
        "encoder starts out reading each element at the square root of its F against the "
        "largest (`weigh_inputs`).",
        "",
    ]


def diagnosis_figures(diagnosis: dict[str, Any]) -> str:
    """The self-diagnosis's scores (:meth:`TrainDiagnosis.as_dict
    <acstate_wrapper.training.evaluation.TrainDiagnosis.as_dict>`) in one sentence, each
    with what it compares; a score that was not measured is left out.

    Example:
        >>> diagnosis_figures({"block_agreement": 0.98, "seed_agreement": None})
        'Agreement of the codes between the training and held-out blocks 0.980.'
        >>> diagnosis_figures(
        ...     {"rarely_seen": {"determinism": 0.937, "transitions": 524, "reference": 1.0}}
        ... )  # doctest: +NORMALIZE_WHITESPACE
        "Training block's transitions of rarely seen (code, action) pairs to their likeliest
        next code 93.7% of 524 (the other pairs' 100.0%)."
    """
    figures = []
    if diagnosis.get("short_horizon_loss") is not None:
        figures.append(
            f"held-out inverse loss at short horizons {diagnosis['short_horizon_loss']:.3f} "
            f"nats (chance {diagnosis['chance_loss']:.3f})"
        )
    if diagnosis.get("block_agreement") is not None:
        figures.append(
            "agreement of the codes between the training and held-out blocks "
            f"{diagnosis['block_agreement']:.3f}"
        )
    if diagnosis.get("counted_loss") is not None:
        head = diagnosis.get("head_loss")
        figures.append(
            "one-step held-out inverse loss of the codes' counted latent MDP "
            f"{diagnosis['counted_loss']:.3f} nats"
            + ("" if head is None else f", of the inverse head {head:.3f}")
        )
    if diagnosis.get("determinism") is not None:
        gain, two_step = diagnosis.get("history_gain"), diagnosis.get("two_step")
        figures.append(
            "held-out block's one-step transitions to their (code, action) pair's likeliest "
            f"next code {100 * diagnosis['determinism']:.1f}%"
            + (
                ""
                if gain is None
                else f", more of them predicted from the step before {100 * gain:+.1f}%"
            )
            + (
                ""
                if two_step is None
                else ", two steps on beyond the counted latent MDP "
                f"{100 * two_step['excess']:+.1f}%"
            )
        )
    if diagnosis.get("rarely_seen") is not None:
        rare = diagnosis["rarely_seen"]
        figures.append(
            "training block's transitions of rarely seen (code, action) pairs to their "
            f"likeliest next code {100 * rare['determinism']:.1f}% of {rare['transitions']} "
            f"(the other pairs' {100 * rare['reference']:.1f}%)"
        )
    if diagnosis.get("seed_agreement") is not None:
        figures.append(
            f"adjusted Rand index with another seed's held-out codes "
            f"{diagnosis['seed_agreement']:.3f}"
        )
    sentence = "; ".join(figures)
    return sentence[:1].upper() + sentence[1:] + "." if figures else ""


@dataclass
class ExploreProgress:
    """One row of the samples table: after ``samples`` steps, what was explored and coded."""

    samples: int
    states_explored: int
    codes_used: int


@dataclass
class ExploreReport:
    """What an exploration run measured (held-out metrics on the block after the budget)."""

    env_id: str
    env_kwargs: dict[str, Any]
    config: dict[str, Any]
    states_explored: int
    num_states: int
    progress: list[ExploreProgress]
    explored_curve: list[tuple[int, int]]
    metrics: DiscoveryMetrics | None
    timings: dict[str, float]
    visits: list[int] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["metrics"] = None if self.metrics is None else self.metrics.as_dict()
        return data


def exploration_markdown(
    report: ExploreReport,
    planning: PlanningResult | None,
    random_curve: list[tuple[int, int]],
    figures: tuple[str, ...] | list[str] = (),
) -> str:
    """The run's figures as Markdown: the samples table (the paper's Table 4) and metrics."""
    m = report.metrics
    lines = [
        f"# AC-State exploration on `{report.env_id}` ({report.config['policy']} policy)",
        "",
        f"kwargs `{json.dumps(report.env_kwargs)}`, {report.config['samples']} samples, seed "
        f"{report.config['seed']}; {sum(report.timings.values()) / 60:.1f} min "
        f"(collect {report.timings['collect']:.0f} s, train {report.timings['train']:.0f} s).",
        "",
        f"**States explored: {report.states_explored}/{report.num_states}**; a random walk "
        f"of the same length: {random_curve[-1][1] if random_curve else 'n/a'}/"
        f"{report.num_states}.",
        "",
        "| samples | ground-truth states explored | learned codes used |",
        "| --- | --- | --- |",
        *[f"| {r.samples} | {r.states_explored} | {r.codes_used} |" for r in report.progress],
        "",
    ]
    if m is not None:
        lines += [
            f"Held-out block ({m.steps} steps after the budget, never trained on): accuracy "
            f"{100 * m.accuracy:.2f}%, dynamics difference error {m.dynamics_error:.2f}%, "
            f"parsimony {m.parsimony:.3f}, {m.codes_used} codes for {m.states_explored} states.",
            "",
        ]
    if planning is not None:
        lines += [
            f"Planning: {planning.successes}/{planning.trials} random start-goal trials reached "
            f"the goal ({100 * planning.success_rate:.1f}%), "
            f"{planning.mean_steps_over_shortest:.2f}x the shortest path on average.",
            "",
        ]
    return markdown_document(lines, figures)
