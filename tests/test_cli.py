"""The ``acstate`` command line: subcommands and options that reach the jobs."""

from __future__ import annotations

from acstate_wrapper.cli import build_parser


def test_cli_play_and_dataset_options_parse():
    args = build_parser().parse_args(["play", "ExoEnvs/NineMaze-v0", "--fps", "5"])
    assert (args.env_id, args.fps, args.run.__name__) == ("ExoEnvs/NineMaze-v0", 5, "play")
    args = build_parser().parse_args(["discover", "--dataset", "exo/ninemaze/random-v0"])
    assert args.dataset == "exo/ninemaze/random-v0"
    assert args.agreement_seeds == 1  # the second seed's training is off by default
    assert build_parser().parse_args(["discover", "--agreement-seeds", "2"]).agreement_seeds == 2
