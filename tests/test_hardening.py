"""Hardening (issue 17): bounded memory, checkpoints that cannot run code or mix, planning
starts that are honoured, errors before work, checked numbers, JSON and run-time inputs.

Each test reproduces one defect found on main and failed there."""

from __future__ import annotations

import importlib.util
import json
import os
import tempfile
import threading
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from hypothesis import HealthCheck, given, settings

import exo_envs  # noqa: F401
from acstate_wrapper import cli
from acstate_wrapper.checkpoint import (
    CONFIG_FILE,
    WEIGHTS_FILE,
    CheckpointError,
    load_model,
    model_digest,
    save_model,
)
from acstate_wrapper.integrations.gym_wrappers import ACStateObservation
from acstate_wrapper.nn.bottleneck import BottleneckConfig
from acstate_wrapper.nn.code_memo import DEFAULT_MAX_BYTES, CodeMemo
from acstate_wrapper.run_folder import RUN_OUTPUTS, atomic_folder, check_writable
from acstate_wrapper.training.trainer import TrainConfig

GRID_KWARGS = {"obs_type": "grid", "num_exo": 1}


def _script(name: str):
    """A benchmark script as a module (its fuzz strategies are shared with the long run)."""
    path = Path(__file__).resolve().parents[1] / "benchmarks" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"benchmark_{name}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


FUZZ = _script("fuzz_checkpoints")
random_observations, untrained_model = FUZZ.random_observations, FUZZ.untrained_model


def grid_env() -> gym.Env:
    return gym.make("ExoEnvs/NineMaze-v0", **GRID_KWARGS)


@pytest.fixture(scope="module")
def checkpoint_and_probe(tmp_path_factory) -> tuple[Path, np.ndarray]:
    return FUZZ.make_checkpoint(tmp_path_factory.mktemp("grid") / "encoder")


@pytest.fixture(scope="module")
def grid_checkpoint(checkpoint_and_probe) -> Path:
    return checkpoint_and_probe[0]


@pytest.fixture(scope="module")
def probe(checkpoint_and_probe) -> np.ndarray:
    return checkpoint_and_probe[1]


def copy_checkpoint(source: Path, target: Path) -> Path:
    target.mkdir(parents=True)
    for name in (CONFIG_FILE, WEIGHTS_FILE):
        (target / name).write_bytes((source / name).read_bytes())
    return target


# ------------------------------------------------------------ 1. bounded cache
def test_code_memo_is_bounded_in_bytes_and_reports_hits():
    env = gym.make("ExoEnvs/NineMaze-v0", obs_type="pixels", num_exo=1, tile_size=16)
    model = untrained_model(env, n_codes=8)
    memo = CodeMemo(model, max_bytes=4096)
    observations = random_observations(env, 64)
    assert observations[0].nbytes > 1000  # a whole-image key
    for start in range(0, 64, 8):
        memo.encode(observations[start : start + 8])
        assert memo.nbytes <= 4096
    assert memo.misses + memo.hits == 64
    again = memo.encode(observations[-8:])
    np.testing.assert_array_equal(again, model.encode(observations[-8:]))
    assert memo.hits >= 8 and 0 < memo.hit_rate <= 1
    assert CodeMemo(model).max_bytes == DEFAULT_MAX_BYTES == 256 * 2**20
    with pytest.raises(ValueError, match="max_bytes"):
        CodeMemo(model, max_bytes=-1)


def test_code_memo_shared_by_threads():
    env = grid_env()
    model = untrained_model(env)
    memo = CodeMemo(model, max_bytes=2000)  # clears often: the race on main
    observations = random_observations(env, 400)
    # one row at a time, as the threads ask: a random encoder's codebook has near-equal
    # vectors, whose nearest one can differ in the last float digit between batch sizes
    expected = np.array([model.encode(observations[i : i + 1])[0] for i in range(400)])
    errors: list[BaseException] = []

    def work(offset: int) -> None:
        try:
            for i in range(offset, 400, 4):
                assert memo.encode(observations[i : i + 1])[0] == expected[i]
        except BaseException as error:
            errors.append(error)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert not errors


# ------------------------------------------------------------ 2. no code from a file
def test_evaluate_never_imports_a_module_named_by_the_checkpoint(
    tmp_path, grid_checkpoint, monkeypatch
):
    folder = copy_checkpoint(grid_checkpoint, tmp_path / "enc")
    meta = json.loads((folder / CONFIG_FILE).read_text())
    meta["extra"]["env_id"] = "evil_acstate_module:ExoEnvs/NineMaze-v0"
    (folder / CONFIG_FILE).write_text(json.dumps(meta))
    marker = tmp_path / "ran"
    (tmp_path / "evil_acstate_module.py").write_text(f"open({str(marker)!r}, 'w').close()\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(SystemExit, match="not a registered Gymnasium id"):
        cli.main(["evaluate", str(folder), "--samples", "50", "--quiet"])
    assert not marker.exists()


# ------------------------------------------------------------ 3. mixed checkpoints
def test_weights_from_another_checkpoint_are_refused(tmp_path, grid_checkpoint, probe):
    other = tmp_path / "other"
    save_model(untrained_model(grid_env(), seed=1), other)
    mixed = copy_checkpoint(grid_checkpoint, tmp_path / "mixed")
    (mixed / WEIGHTS_FILE).write_bytes((other / WEIGHTS_FILE).read_bytes())
    with pytest.raises(CheckpointError, match="mixes two checkpoints"):
        load_model(mixed)
    np.testing.assert_array_equal(
        load_model(grid_checkpoint).encode(probe), load_model(grid_checkpoint).encode(probe)
    )


def test_save_model_keeps_the_old_checkpoint_until_the_new_one_is_whole(
    tmp_path, grid_checkpoint, probe, monkeypatch
):
    folder = copy_checkpoint(grid_checkpoint, tmp_path / "enc")
    old_codes = load_model(folder).encode(probe)
    import acstate_wrapper.checkpoint as checkpoint

    def half_write(state, path, metadata=None):
        Path(path).write_bytes(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(checkpoint, "save_file", half_write)
    with pytest.raises(OSError, match="disk full"):
        save_model(untrained_model(grid_env(), seed=5), folder)
    np.testing.assert_array_equal(load_model(folder).encode(probe), old_codes)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["enc"]  # no staging left


def test_discover_rerun_replaces_the_whole_folder_or_nothing(tmp_path, monkeypatch):
    from acstate_wrapper.jobs import discover as job

    config = TrainConfig(steps=60, batch_size=32, max_k=3, num_threads=1, eval_every=30)
    out = tmp_path / "run"
    job.discover("ExoEnvs/NineMaze-v0", 200, env_kwargs=GRID_KWARGS, config=config, out=out,
                 eval_samples=100, progress=False)  # fmt: skip
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    weights = (out / "encoder" / WEIGHTS_FILE).read_bytes()

    def fail(*args, **kwargs):
        raise RuntimeError("interrupted while plotting")

    monkeypatch.setattr(job, "plot_cooccurrence", fail)
    with pytest.raises(RuntimeError, match="interrupted"):
        job.discover("ExoEnvs/NineMaze-v0", 200, seed=1, env_kwargs=GRID_KWARGS,
                     config=config, out=out, eval_samples=100, progress=False)  # fmt: skip
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before
    assert (out / "encoder" / WEIGHTS_FILE).read_bytes() == weights
    load_model(out / "encoder")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_atomic_folder_refuses_to_replace_foreign_files(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match=r"notes\.txt"), atomic_folder(tmp_path, RUN_OUTPUTS):
        pass
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_fallback_swap_and_recovery_after_a_crash_between_renames(tmp_path, monkeypatch):
    import acstate_wrapper.run_folder as run_folder

    target = tmp_path / "run"
    with atomic_folder(target) as staged:
        (staged / "a.json").write_text("old")
    monkeypatch.setattr(run_folder, "_exchange", lambda a, b: False)  # no renameat2
    with atomic_folder(target) as staged:
        (staged / "a.json").write_text("new")
    assert (target / "a.json").read_text() == "new"
    assert (target.stat().st_mode & 0o777) == 0o777 & ~run_folder._umask()
    # a crash after the first rename of the fallback: only the old sibling is left
    aside = tmp_path / f".run{run_folder.OLD_TAG}123"
    target.rename(aside)
    run_folder.recover(target)
    assert (target / "a.json").read_text() == "new" and not aside.exists()
    dead = tmp_path / f".run{run_folder.STAGING_TAG}999999999-x"  # a killed writer's folder
    dead.mkdir()
    run_folder.recover(target)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


# ------------------------------------------------------------ 4. planning starts
@pytest.mark.parametrize(
    "env_id", ["ExoEnvs/HouseNav-v0", "ExoEnvs/DistractorArmSmall-v0", "ExoEnvs/NineMaze-v0"]
)
def test_reset_honours_endo_state_or_refuses_it(env_id):
    env = gym.make(env_id).unwrapped
    n = env.num_endo_states
    for state in (0, n // 2, n - 1):
        _, info = env.reset(seed=7, options={"endo_state": state})
        assert info["endo_state"] == state
        _, info = env.reset(seed=7, options={"endo_state": np.int64(state)})
        assert info["endo_state"] == state
    for bad in (-1, n, "x", True, 1.0, None):
        with pytest.raises((ValueError, TypeError), match="endo_state"):
            env.reset(seed=0, options={"endo_state": bad})


# ------------------------------------------------------------ 5. errors before work
def _no_work(monkeypatch):
    from acstate_wrapper.jobs import discover as job

    def collect(*args, **kwargs):
        raise AssertionError("collected before checking the output folder")

    monkeypatch.setattr(job, "collect_runs", collect)


def test_discover_checks_its_output_folder_first(tmp_path, monkeypatch):
    _no_work(monkeypatch)
    a_file = tmp_path / "file"
    a_file.write_text("x")
    for out, message in (
        (a_file, "is an existing file"),
        (a_file / "sub", "is a file"),
    ):
        with pytest.raises(SystemExit, match=message):
            cli.main(["discover", "--out", str(out), "--samples", "50", "--quiet"])
    (tmp_path / "other.txt").write_text("keep")
    with pytest.raises(SystemExit, match="holds entries this command does not write"):
        cli.main(["discover", "--out", str(tmp_path), "--samples", "50", "--quiet"])


def test_discover_refuses_samples_that_cannot_fit_in_memory(tmp_path, monkeypatch):
    _no_work(monkeypatch)
    argv = ["discover", "ExoEnvs/DistractorArm-v0", "--samples", "10000000", "--quiet"]
    with pytest.raises(SystemExit, match=r"GiB, more than the .* GiB of free memory"):
        cli.main([*argv, "--out", str(tmp_path / "run")])


def test_collecting_refuses_a_trajectory_that_cannot_fit_in_memory(monkeypatch):
    """From Python too (the wrapper's pretraining, ``discover``): the recorder refuses
    before the first step, with the fix, instead of being killed part way through."""
    import acstate_wrapper.data as data

    env = gym.make("ExoEnvs/NineMaze-v0")  # (80, 720, 3) frames: 173 KiB each
    steps = []
    env = gym.wrappers.TransformObservation(env, lambda obs: steps.append(1) or obs, None)
    monkeypatch.setattr(data, "available_memory_bytes", lambda: 100 * 2**20)
    with pytest.raises(MemoryError, match=r"1,001 observations .* GiB of free memory; make the"):
        data.collect_random(env, 1000, seed=0, progress=False)
    assert len(steps) == 1  # the reset's frame only: not one step was taken
    data.collect_random(env, 500, seed=0, progress=False)  # 84 MiB: fits


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write read-only folders")
def test_discover_refuses_a_read_only_folder(tmp_path, monkeypatch):
    _no_work(monkeypatch)
    tmp_path.chmod(0o500)
    try:
        with pytest.raises(SystemExit, match="not writable"):
            cli.main(["discover", "--out", str(tmp_path / "run"), "--quiet"])
    finally:
        tmp_path.chmod(0o700)


def test_check_writable_accepts_a_previous_run(tmp_path):
    (tmp_path / "encoder").mkdir()
    (tmp_path / "metrics.json").write_text("{}")
    assert check_writable(tmp_path, RUN_OUTPUTS) == tmp_path


# ------------------------------------------------------------ 6. checked numbers
@pytest.mark.parametrize(
    "argv, option",
    [
        (["discover", "--max-k", "0"], "--max-k"),
        (["discover", "--max-k", "-3"], "--max-k"),
        (["discover", "--n-codes", "0"], "--n-codes"),
        (["discover", "--n-codes", "-4"], "--n-codes"),
        (["discover", "--steps", "0"], "--steps"),
        (["discover", "--samples", str(10**12)], "--samples"),
        (["discover", "--seed", "-1"], "--seed"),
        (["explore", "--n-codes", "0"], "--n-codes"),
        (["explore", "--planning-trials", "-1"], "--planning-trials"),
        (["demo", "--steps", "-1"], "--steps"),
        (["evaluate", "enc", "--samples", "0"], "--samples"),
        (["discover", "--env-kwargs", "[1,2]"], "--env-kwargs"),
        (["explore", "--env-kwargs", "{bad"], "--env-kwargs"),
        (["evaluate", "enc", "--env-kwargs", "null"], "--env-kwargs"),
    ],
)
def test_cli_numbers_and_json_are_checked_by_the_parser(argv, option, capsys):
    start = time.perf_counter()
    with pytest.raises(SystemExit) as raised:
        cli.main(argv)
    assert raised.value.code == 2 and time.perf_counter() - start < 5
    assert f"argument {option}: must be" in capsys.readouterr().err


def test_cli_help_shows_defaults_choices_examples_version(capsys):
    parser = cli.build_parser()
    top = parser.format_help()
    assert "examples:" in top and "acstate discover" in top and "``" not in top
    with pytest.raises(SystemExit):
        cli.main(["--version"])
    assert capsys.readouterr().out.strip().startswith("acstate ")
    sub = parser._subparsers._group_actions[0].choices
    explore = sub["explore"].format_help()
    assert "{planner,random}" in explore and "(default: 25000)" in explore
    discover = sub["discover"].format_help()
    assert "(default: 3000)" in discover and "{auto,mlp,cnn,tiles}" in discover
    assert "`" not in sub["evaluate"].format_help()
    defaults = TrainConfig()
    assert f"(default {defaults.steps})" in discover and f"(default {defaults.max_k})" in discover
    assert f"(default {defaults.bottleneck.n_codes})" in discover


def test_cli_choices_match_the_library():
    from acstate_wrapper.jobs.explore import POLICIES
    from acstate_wrapper.nn.encoders import ENCODER_KINDS
    from acstate_wrapper.training.objectives import OBJECTIVES

    assert sorted(cli.OBJECTIVE_NAMES) == sorted(OBJECTIVES)
    assert ("auto", *ENCODER_KINDS) == cli.ENCODER_KINDS
    assert tuple(cli.POLICIES) == tuple(POLICIES)


@pytest.mark.parametrize(
    "field, value",
    [("steps", 0), ("max_k", 0), ("batch_size", 0), ("lr", 0.0), ("val_fraction", 1.0),
     ("eval_every", 0), ("patience", 0), ("seed", -1), ("steps", 2.5), ("max_k", True),
     ("bottleneck", BottleneckConfig(n_codes=0)), ("objective", "nope")],
)  # fmt: skip
def test_train_config_refuses_settings_that_cannot_train(field, value):
    name = "n_codes" if field == "bottleneck" else field
    with pytest.raises((ValueError, TypeError), match=name if field != "objective" else "nope"):
        TrainConfig(**{field: value})


@pytest.mark.parametrize(
    "field, value",
    [("planner_samples", 0), ("max_refit_every", 10), ("min_prob", 1.5), ("seed", -2),
     ("train", {"steps": 10})],
)  # fmt: skip
def test_explore_config_refuses_impossible_settings(field, value):
    from acstate_wrapper.jobs.explore import ExploreConfig

    with pytest.raises((ValueError, TypeError), match=field):
        ExploreConfig(**{field: value})


@pytest.mark.parametrize(
    "env_id, kwargs, match",
    [("ExoEnvs/DistractorArm-v0", {"image_size": 69613}, r"image_size must be in \[32, 1024\]"),
     ("ExoEnvs/HouseNav-v0", {"view_size": 10**6}, r"view_size must be in \[8, 1024\]"),
     ("ExoEnvs/NineMaze-v0", {"tile_size": 1000, "num_exo": 1000}, "MiB frames"),
     ("ExoEnvs/PeriodicCart-v0", {"cell_pixels": 4116}, "52784 MiB frames"),
     ("ExoEnvs/PeriodicCart-v0", {"num_exo": 10**6}, r"num_exo must be in \[0, 1024\]")],
)  # fmt: skip
def test_image_sizes_are_bounded(env_id, kwargs, match):
    """Found by benchmarks/fuzz_checkpoints.py: image_size=69613 hung for minutes, and
    the cart's cell_pixels=4116 asked for a 51.5 GiB frame (a worker killed for memory)."""
    start = time.perf_counter()
    with pytest.raises(ValueError, match=match):
        gym.make(env_id, **kwargs)
    assert time.perf_counter() - start < 5


def test_huge_num_exo_fails_fast():
    start = time.perf_counter()
    with pytest.raises(ValueError, match=r"num_exo must be in \[0, 1024\]"):
        gym.make("ExoEnvs/NineMaze-v0", num_exo=10**9)
    assert time.perf_counter() - start < 5  # main: no answer in minutes


# ------------------------------------------------------------ 7. JSON fields
def _edited(source: Path, target: Path, edit) -> Path:
    folder = copy_checkpoint(source, target)
    meta = json.loads((folder / CONFIG_FILE).read_text())
    edit(meta)
    meta["model_sha256"] = model_digest(meta["model"])  # a careful editor re-signs it
    (folder / CONFIG_FILE).write_text(json.dumps(meta))
    return folder


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("obs_low", 2.0, "obs_high: must exceed obs_low"),
        ("obs_high", 0.0, "obs_high: must exceed obs_low"),
        ("obs_low", -5.0, "outside the range of uint8"),
        ("obs_high", 1e300, "outside the range of uint8"),
        ("obs_shape", [11, "x"], r"obs_shape\[1\] must be an integer"),
        ("obs_shape", None, "obs_shape must be a list"),
        ("obs_shape", [0, 5], r"obs_shape\[0\] must be in"),
        ("obs_dtype", "object", "obs_dtype must be one of"),
        ("head_hidden", 20000, "head_hidden must be in"),
        ("head_hidden", 8000, "refused before allocating"),
        ("max_k", "3", "max_k must be an integer"),
        ("encoder", [], "model.encoder: must be a JSON object"),
        ("head", "evil.module", "head must be one of"),
        ("surprise", 1, "model.surprise: unknown key"),
    ],
)
def test_malformed_model_fields_name_the_field(tmp_path, grid_checkpoint, monkeypatch, field,
                                               value, message):  # fmt: skip
    import acstate_wrapper.checkpoint as checkpoint

    folder = _edited(grid_checkpoint, tmp_path / "enc", lambda m: m["model"].update({field: value}))

    def never(*args, **kwargs):
        raise AssertionError("a module was allocated before the config was checked")

    monkeypatch.setattr(checkpoint, "ACStateModel", never)
    with pytest.raises(CheckpointError, match=message):
        load_model(folder)


def test_edited_bounds_that_pass_the_schema_are_refused(tmp_path, grid_checkpoint):
    folder = copy_checkpoint(grid_checkpoint, tmp_path / "enc")
    meta = json.loads((folder / CONFIG_FILE).read_text())
    meta["model"]["obs_high"] = 200.0  # valid for uint8, but not what the encoder learned
    (folder / CONFIG_FILE).write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="model section was changed after saving"):
        load_model(folder)
    meta["model_sha256"] = model_digest(meta["model"])
    (folder / CONFIG_FILE).write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="differs from the one saved inside"):
        load_model(folder)


@pytest.mark.parametrize(
    "content, message",
    [
        (b"[1, 2]", "must hold a JSON object"),
        (b"null", "must hold a JSON object"),
        (b"\xff\xfe{}", "not UTF-8"),
        (b'{"format": NaN}', "not valid JSON"),
        (b'{"format": true}', "checkpoint format True"),
        (b"[" * 100_000, "not valid JSON"),
    ],
)
def test_malformed_config_files_raise_checkpoint_error(tmp_path, grid_checkpoint, content,
                                                       message):  # fmt: skip
    folder = copy_checkpoint(grid_checkpoint, tmp_path / "enc")
    (folder / CONFIG_FILE).write_bytes(content)
    with pytest.raises(CheckpointError, match=message):
        load_model(folder)


FAST = settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck))


@FAST
@given(FUZZ.MUTATIONS)
def test_fuzzed_config_mutations_are_refused_or_harmless(grid_checkpoint, probe, mutation):
    meta = json.loads((grid_checkpoint / CONFIG_FILE).read_text())
    FUZZ.load_mutated(grid_checkpoint, FUZZ.mutate(meta, *mutation), probe)


@settings(FAST, max_examples=25)
@given(FUZZ.ENV_CASES)
def test_fuzzed_env_kwargs_are_refused_or_work(case):
    FUZZ.make_fuzzed_env(*case)


# ------------------------------------------------------------ 8. run-time inputs
def test_wrapper_refuses_bad_observations(grid_checkpoint):
    wrapped = ACStateObservation(grid_env(), grid_checkpoint)
    obs, _ = wrapped.env.reset(seed=0)
    assert isinstance(wrapped.observation(obs), int)
    with pytest.raises(ValueError, match="shape"):
        wrapped.observation(obs[:, :-1])
    with pytest.raises(ValueError, match="outside the observation space"):
        wrapped.observation(np.full_like(obs, 7))
    with pytest.raises(ValueError, match="outside the observation space"):
        wrapped.observation(obs.astype(np.int64) - 1)
    with pytest.raises(ValueError, match="NaN or inf"):
        wrapped.observation(np.where(obs == 0, np.nan, obs.astype(np.float64)))


class Float64Observations(gym.Env):
    """A float32 Box whose observations arrive as float64 arrays (common in user envs)."""

    observation_space = spaces.Box(0.0, 1.0, (3,), np.float32)
    action_space = spaces.Discrete(3)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.position = 0
        return self._obs(), {}

    def step(self, action):
        self.position = int(np.clip(self.position + int(action) - 1, 0, 4))
        return self._obs(), 0.0, False, False, {}

    def _obs(self):
        return np.array([self.position / 4, self.np_random.random(), 0.5], dtype=np.float64)


TINY = TrainConfig(steps=80, batch_size=32, max_k=3, num_threads=1, eval_every=40,
                   bottleneck=BottleneckConfig(n_codes=8))  # fmt: skip


def test_float64_observations_from_a_float32_space_pretrain_and_wrap(tmp_path):
    wrapped = ACStateObservation(
        Float64Observations(), pretrain_steps=300, train_config=TINY, save_dir=tmp_path / "e",
        progress=False,
    )  # fmt: skip
    obs, _ = wrapped.reset(seed=0)
    assert isinstance(obs, int) and load_model(tmp_path / "e").config.obs_dtype == "float32"


def test_failed_pretraining_leaves_no_temporary_folder(tmp_path, monkeypatch):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    never_quantises = TrainConfig(steps=20, batch_size=16, max_k=3, num_threads=1,
                                  eval_every=10, quantize_after=1.0)  # fmt: skip
    with pytest.raises(CheckpointError, match="before quantization started"):
        ACStateObservation(grid_env(), pretrain_steps=100, train_config=never_quantises,
                           progress=False)  # fmt: skip
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith("acstate-")] == []
