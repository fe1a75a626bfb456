"""The ``acstate`` command line: subcommands and options that reach the jobs."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import re

import pytest

from acstate_wrapper.cli import _train_config, build_parser, main
from acstate_wrapper.config_json import from_json, from_json_file
from acstate_wrapper.jobs.discover import make_env
from acstate_wrapper.nn.bottleneck import BottleneckConfig
from acstate_wrapper.nn.encoders import EncoderConfig
from acstate_wrapper.training.trainer import TrainConfig


def test_cli_play_and_dataset_options_parse():
    args = build_parser().parse_args(["play", "ExoEnvs/NineMaze-v0", "--fps", "5"])
    assert (args.env_id, args.fps, args.run.__name__) == ("ExoEnvs/NineMaze-v0", 5, "play")
    args = build_parser().parse_args(["discover", "--dataset", "exo/ninemaze/random-v0"])
    assert args.dataset == "exo/ninemaze/random-v0"
    assert args.agreement_seeds == 1  # the second seed's training is off by default
    assert build_parser().parse_args(["discover", "--agreement-seeds", "2"]).agreement_seeds == 2


# ---------------------------------------------------------------- discover --config
def _write(path, data) -> str:
    path.write_text(json.dumps(data))
    return str(path)


def test_print_config_has_every_field_with_help_and_loads_back(capsys):
    main(["discover", "--print-config"])
    printed = json.loads(capsys.readouterr().out)
    assert from_json(TrainConfig, printed) == TrainConfig()
    sections = [(printed, TrainConfig), (printed["encoder"], EncoderConfig)]
    sections.append((printed["bottleneck"], BottleneckConfig))
    for section, cls in sections:
        for field in dataclasses.fields(cls):
            assert section[f"// {field.name}"], f"{cls.__name__}.{field.name} has no help"
            assert "`" not in section[f"// {field.name}"]


def test_a_run_record_loads_as_a_config_file(tmp_path):
    config = TrainConfig(steps=77, encoder=EncoderConfig(tile_width=3, token_mixing=True))
    path = _write(tmp_path / "run.json", dataclasses.asdict(config))  # what metrics.json holds
    assert from_json_file(TrainConfig, path) == config


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"stpes": 5}, r"unknown key 'stpes' \(TrainConfig has the keys: objective, .*steps"),
        ({"encoder": {"hiden": 5}}, r"unknown key 'encoder.hiden' \(EncoderConfig has .*hidden"),
        ({"steps": "5"}, r"key 'steps' must be an integer, got \"5\" \(a string\)"),
        ({"lr": True}, r"key 'lr' must be a number, got true"),
        ({"bottleneck": {"fsq_levels": [5, "a"]}}, r"key 'bottleneck.fsq_levels\[1\]' must be an"),
        ({"bottleneck": 16}, r"key 'bottleneck' must be a JSON object, got a number"),
        ({"steps": 0}, r"steps must be >= 1, got 0"),
        ([1, 2], r"the configuration must be a JSON object, got a list"),
    ],
)
def test_a_bad_config_file_names_the_key(tmp_path, data, message):
    path = _write(tmp_path / "bad.json", data)
    with pytest.raises(SystemExit, match=f"acstate discover: {re.escape(path)}: {message}"):
        main(["discover", "--config", path, "--print-config"])


def test_flags_override_the_config_file(tmp_path):
    path = _write(
        tmp_path / "train.json",
        {"steps": 7, "seed": 3, "lr": 0.01, "bottleneck": {"n_codes": 8, "latent_dim": 4}},
    )
    args = build_parser().parse_args(["discover", "--config", path, "--steps", "9"])
    config = _train_config(args)
    assert (config.steps, config.seed, config.lr, config.bottleneck.latent_dim) == (9, 3, 0.01, 4)
    argv = ["discover", "--config", path, "--n-codes", "32", "--seed", "1", "--encoder", "mlp"]
    config = _train_config(build_parser().parse_args(argv))
    assert (config.steps, config.seed, config.bottleneck.n_codes) == (7, 1, 32)
    assert (config.bottleneck.latent_dim, config.encoder.kind) == (4, "mlp")


@pytest.mark.skipif(importlib.util.find_spec("tensorboard") is None, reason="needs tensorboard")
@pytest.mark.filterwarnings("ignore::acstate_wrapper.training.evaluation.DiscoveryWarning")
def test_discover_with_a_config_file_logs_to_tensorboard(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tiny = {"steps": 60, "batch_size": 32, "max_k": 4, "eval_every": 20, "num_threads": 1}
    path = _write(tmp_path / "train.json", {**tiny, "bottleneck": {"n_codes": 16}})
    logs, out = tmp_path / "tb", tmp_path / "run"
    argv = ["discover", "--config", path, "--samples", "300", "--eval-samples", "100"]
    argv += ["--env-kwargs", '{"obs_type": "grid", "num_exo": 1}', "--out", str(out)]
    main([*argv, "--tensorboard", str(logs), "--quiet"])
    events = EventAccumulator(str(logs))
    events.Reload()
    assert {"train/val_loss", "train/codes_used", "train/gate_weight"} <= set(
        events.Tags()["scalars"]
    )
    metrics = json.loads((out / "metrics.json").read_text())
    steps = [event.step for event in events.Scalars("train/val_loss")]
    assert steps == [record["step"] for record in metrics["history"]]
    assert metrics["run"]["train_config"]["steps"] == 60


def test_an_id_without_its_namespace_gets_the_namespaced_one_suggested():
    with pytest.raises(ValueError, match=r"did you mean 'ExoEnvs/NineMaze-v0'\?"):
        make_env("NineMaze-v0", {})
    with pytest.raises(ValueError, match=r"registered ExoEnvs ids: .*ExoEnvs/NineMaze-v0"):
        make_env("NoSuchMaze-v0", {})
    with pytest.raises(ValueError, match=r"registers when imported .* 'package:Id'"):
        make_env("NoSuchGrid-v0", {})  # as for a MiniGrid id before minigrid is imported
    with pytest.raises(ValueError, match=r"cannot make 'nosuchpackage:Any-v0' \(No module"):
        make_env("nosuchpackage:Any-v0", {})
    assert make_env("minigrid:MiniGrid-Empty-8x8-v0", {}).spec.id == "MiniGrid-Empty-8x8-v0"
