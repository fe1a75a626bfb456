"""Fuzzing what a careless or hostile user can hand us: checkpoint JSON and env kwargs.

* **Checkpoint JSON**: one field of a saved encoder's ``config.json`` set to a random JSON
  value (or deleted), with ``model_sha256`` recomputed half of the time (an editor who
  knows the format). Every load must raise ``CheckpointError``/``ValueError``/``TypeError``
  with a message, or give exactly the codes of the unedited checkpoint on a probe batch.
* **Env kwargs**: ``gym.make(id, **kwargs)`` for every registered id with random values for
  its constructor arguments. Every call must raise ``ValueError``/``TypeError`` with a
  message, or make an env whose ``reset`` and ``step`` return observations in its space.
  A case that takes more than ``--slow`` seconds of CPU time counts as a failure (a hang).

Any other exception (``IndexError``, ``KeyError``, ``AttributeError``, ...), a silent
change of codes or a hang is a failure; the script prints each failure and writes the
counts to ``--out``.

Run:
    python benchmarks/fuzz_checkpoints.py                     # 2,000 + 1,000 examples (minutes)
    python benchmarks/fuzz_checkpoints.py --quick             # seconds
"""

from __future__ import annotations

import argparse
import contextlib
import inspect
import json
import signal
import tempfile
from collections import Counter
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium.envs.registration import load_env_creator
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import exo_envs
from acstate_wrapper.checkpoint import (
    CONFIG_FILE,
    WEIGHTS_FILE,
    CheckpointError,
    load_model,
    model_digest,
    save_model,
)
from acstate_wrapper.nn.bottleneck import BottleneckConfig
from acstate_wrapper.nn.model import ACStateModel, ModelConfig

DELETE = "<delete>"
FIELDS = [
    "format", "model", "extra", "weights_sha256", "model_sha256", "acstate_version",
    "model.obs_shape", "model.obs_dtype", "model.obs_low", "model.obs_high", "model.n_actions",
    "model.max_k", "model.head_hidden", "model.k_embedding", "model.head", "model.encoder",
    "model.encoder.kind", "model.encoder.hidden", "model.encoder.out_dim",
    "model.encoder.tile_width", "model.encoder.token_pool", "model.encoder.token_dim",
    "model.encoder.mixer_depth", "model.encoder.token_mixing", "model.encoder.cnn_input",
    "model.bottleneck", "model.bottleneck.latent_dim", "model.bottleneck.quantizer",
    "model.bottleneck.n_codes", "model.bottleneck.fsq_levels", "model.bottleneck.ema_decay",
    "model.bottleneck.dead_code_threshold",
]  # fmt: skip

SCALARS = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-3, 300),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.sampled_from(["auto", "tiles", "cnn", "mlp", "vq", "fsq", "uint8", "float32", "os:sep"]),
)
VALUES = st.one_of(
    SCALARS,
    st.lists(SCALARS, max_size=4),
    st.dictionaries(st.text(max_size=6), SCALARS, max_size=3),
)
MUTATIONS = st.tuples(st.sampled_from(FIELDS), st.one_of(VALUES, st.just(DELETE)), st.booleans())


def mutate(meta: dict[str, Any], path: str, value: Any, resign: bool) -> dict[str, Any]:
    """``meta`` with one field set (or deleted); ``resign``: recompute ``model_sha256``."""
    meta = json.loads(json.dumps(meta))
    *parents, leaf = path.split(".")
    node = meta
    for name in parents:
        node = node[name]
    if value == DELETE:
        node.pop(leaf, None)
    else:
        node[leaf] = value
    if resign and isinstance(meta.get("model"), dict):
        with contextlib.suppress(ValueError):  # NaN has no JSON: the file keeps it as text
            meta["model_sha256"] = model_digest(meta["model"])
    return meta


def random_observations(env: gym.Env, n: int, seed: int = 0) -> np.ndarray:
    """``n`` observations of a seeded uniformly random walk."""
    env.reset(seed=seed)
    env.action_space.seed(seed)
    return np.stack([env.step(env.action_space.sample())[0] for _ in range(n)])


def untrained_model(env: gym.Env, seed: int = 0, n_codes: int = 16) -> ACStateModel:
    """A random-weight encoder for ``env`` with an initialised codebook (in milliseconds)."""
    space = env.observation_space
    config = ModelConfig(
        obs_shape=tuple(space.shape), obs_dtype=str(space.dtype),
        obs_low=float(np.min(space.low)), obs_high=float(np.max(space.high)),
        n_actions=int(env.action_space.n), max_k=4, bottleneck=BottleneckConfig(n_codes=n_codes),
    )  # fmt: skip
    torch.manual_seed(seed)
    model = ACStateModel(config).eval()
    with torch.no_grad():
        sample = random_observations(env, 2 * n_codes, seed)
        model.quantizer.initialise(model.features(torch.as_tensor(sample)))
    return model


def make_checkpoint(folder: Path) -> tuple[Path, np.ndarray]:
    """A small encoder for the NineMaze grid and a probe batch of 200 observations."""
    env = gym.make("ExoEnvs/NineMaze-v0", obs_type="grid", num_exo=1)
    save_model(untrained_model(env), folder, extra={"env_id": "ExoEnvs/NineMaze-v0"})
    return folder, random_observations(env, 200, seed=3)


def load_mutated(source: Path, meta: dict[str, Any], probe: np.ndarray) -> str:
    """``"refused"`` or ``"same codes"``; raises AssertionError on a silent change or an
    error without a message (other exceptions propagate: they are failures too)."""
    reference = load_model(source).encode(probe)
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch) / "enc"
        folder.mkdir()
        (folder / WEIGHTS_FILE).write_bytes((source / WEIGHTS_FILE).read_bytes())
        (folder / CONFIG_FILE).write_text(json.dumps(meta))
        try:
            model = load_model(folder)
        except (CheckpointError, ValueError, TypeError) as error:
            assert str(error), "an error without a message"
            return "refused"
        codes = model.encode(probe)
    assert np.array_equal(codes, reference), f"silent load with changed codes: {meta}"
    return "same codes"


# ------------------------------------------------------------------ env kwargs
def constructor_arguments(env_id: str) -> list[str]:
    """The named constructor arguments of a registered env (through ``**kwargs`` subclasses)."""
    creator = load_env_creator(gym.spec(env_id).entry_point)
    names: list[str] = []
    for cls in inspect.getmro(creator):
        if "__init__" in vars(cls):
            params = inspect.signature(vars(cls)["__init__"]).parameters.values()
            names += [p.name for p in params if p.kind is p.POSITIONAL_OR_KEYWORD]
            if not any(p.kind is p.VAR_KEYWORD for p in params):
                break
    return sorted(set(names) - {"self", "render_mode"})


ENV_IDS = sorted(exo_envs.ENV_SPECS)
ENV_CASES = st.sampled_from(ENV_IDS).flatmap(
    lambda env_id: st.tuples(
        st.just(env_id),
        st.dictionaries(st.sampled_from(constructor_arguments(env_id)), VALUES, max_size=3),
    )
)


class Slow(Exception):
    """A case ran past its time limit."""


@contextlib.contextmanager
def time_limit(seconds: float):
    """Raise :class:`Slow` after ``seconds`` of this process's CPU time (not wall-clock
    time, which other jobs on a shared machine stretch many times over)."""

    def alarm(*_: Any) -> None:
        raise Slow(f"no answer within {seconds} s of CPU time")

    previous = signal.signal(signal.SIGPROF, alarm)
    signal.setitimer(signal.ITIMER_PROF, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_PROF, 0)
        signal.signal(signal.SIGPROF, previous)


def make_fuzzed_env(env_id: str, kwargs: dict[str, Any]) -> str:
    """``"refused"`` or ``"made"`` (and stepped: observations in the space)."""
    try:
        env = gym.make(env_id, disable_env_checker=True, **kwargs)
    except (ValueError, TypeError) as error:
        assert str(error), "an error without a message"
        return "refused"
    obs, _ = env.reset(seed=0)
    assert obs in env.observation_space, f"reset observation outside the space: {kwargs}"
    obs, *_ = env.step(env.action_space.sample())
    assert obs in env.observation_space, f"step observation outside the space: {kwargs}"
    env.close()
    return "made"


def run(examples: int, env_examples: int, slow: float) -> dict[str, Any]:
    outcomes: Counter[str] = Counter()
    failures: list[str] = []

    def record(kind: str, case: Any, attempt) -> None:
        try:
            with time_limit(slow):
                outcomes[f"{kind}: {attempt()}"] += 1
        except Exception as error:
            outcomes[f"{kind}: FAILURE"] += 1
            failures.append(f"{kind} {case!r}: {type(error).__name__}: {str(error)[:300]}")

    with tempfile.TemporaryDirectory() as scratch:
        source, probe = make_checkpoint(Path(scratch) / "encoder")
        meta = json.loads((source / CONFIG_FILE).read_text())
        quiet = {"deadline": None, "suppress_health_check": list(HealthCheck), "database": None}

        @settings(max_examples=examples, **quiet)
        @given(MUTATIONS)
        def checkpoints(mutation):
            record(
                "checkpoint", mutation, lambda: load_mutated(source, mutate(meta, *mutation), probe)
            )

        @settings(max_examples=env_examples, **quiet)
        @given(ENV_CASES)
        def env_kwargs(case):
            record("env kwargs", case, lambda: make_fuzzed_env(*case))

        checkpoints()
        env_kwargs()
    return {
        "checkpoint_examples": sum(v for k, v in outcomes.items() if k.startswith("checkpoint")),
        "env_examples": sum(v for k, v in outcomes.items() if k.startswith("env")),
        "outcomes": dict(sorted(outcomes.items())),
        "failures": failures,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--examples", type=int, default=2000, help="checkpoint mutations")
    parser.add_argument("--env-examples", type=int, default=1000, help="env kwargs cases")
    parser.add_argument("--slow", type=float, default=20.0, help="CPU seconds: a hang")
    parser.add_argument("--quick", action="store_true", help="50 + 30 examples")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/fuzz.json"))
    args = parser.parse_args()
    if args.quick:
        args.examples, args.env_examples = 50, 30
    result = run(args.examples, args.env_examples, args.slow)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(json.dumps({k: v for k, v in result.items() if k != "failures"}, indent=2))
    for failure in result["failures"]:
        print("FAILURE", failure)
    raise SystemExit(1 if result["failures"] else 0)


if __name__ == "__main__":
    main()
