"""DQN on DistractorArm's goal task with the AC-State latent wrapper.

``ExoEnvs/DistractorArmGoal-v0``: a robot arm on a 3x3 grid of positions among
exogenous video distractors (64x64 images); reach position 0 within 50 steps. An
encoder is pretrained on wrap (random policy), then DQN learns on one-hot codes through
:class:`~acstate_wrapper.integrations.gym_wrappers.VecACStateObservation` (one forward pass per vec
step, terminal observations encoded too). After every chunk of DQN steps SB3's
``evaluate_policy`` runs deterministic episodes (``info["is_success"]``: goal reached);
success against environment steps (pretraining included) is printed, saved and
plotted. DQN learns chunk by chunk (``reset_num_timesteps=False``), so each chunk
restarts its exploration schedule: the setting the results were measured with.
``--tensorboard DIR`` logs SB3's training curves.

Run:
    python examples/dqn_arm.py           # full scale (minutes), writes examples/results/
    python examples/dqn_arm.py --quick   # seconds, for tests
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
from goal_success import (  # beside this script
    add_sb3_flags,
    check_sb3_flags,
    plot_success,
    success_rate,
    write_results,
)
from stable_baselines3 import DQN
from stable_baselines3.common.env_util import make_vec_env

import exo_envs  # noqa: F401  (registers the envs)
from acstate_wrapper import ACStateObservation, TrainConfig, VecACStateObservation

ENV_ID = "ExoEnvs/DistractorArmGoal-v0"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--pretrain-steps", type=int, default=10_000)
    parser.add_argument(
        "--train-steps", type=int, default=TrainConfig.steps, help="encoder gradient steps"
    )
    parser.add_argument("--chunk", type=int, default=2000, help="DQN steps between evaluations")
    parser.add_argument("--chunks", type=int, default=8)
    parser.add_argument("--episodes", type=int, default=10, help="episodes per evaluation")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("examples/results"))
    parser.add_argument("--quick", action="store_true", help="tiny budgets, for tests")
    add_sb3_flags(parser)
    args = parser.parse_args()
    check_sb3_flags(parser, args.tensorboard)
    if args.quick:
        args.pretrain_steps, args.train_steps, args.chunk, args.chunks = 300, 60, 100, 2
        args.episodes = 1
    args.out.mkdir(parents=True, exist_ok=True)

    # the default configuration, as `acstate bench arm` trains it
    config = TrainConfig(
        steps=args.train_steps,
        batch_size=32 if args.quick else TrainConfig.batch_size,
        seed=args.seed,
        num_threads=1,
    )
    wrapped = ACStateObservation(
        gym.make(ENV_ID),
        pretrain_steps=args.pretrain_steps,
        train_config=config,
        seed=args.seed,
        save_dir=args.out / "encoder_arm",
        one_hot=True,
    )
    venv = VecACStateObservation(
        make_vec_env(ENV_ID, n_envs=4, seed=args.seed), wrapped.checkpoint, one_hot=True
    )
    model = DQN(
        "MlpPolicy",
        venv,
        learning_starts=200,
        buffer_size=20_000,
        batch_size=64,
        exploration_fraction=0.3,
        target_update_interval=250,
        train_freq=1,
        seed=args.seed,
        verbose=0,
        tensorboard_log=args.tensorboard,
    )
    eval_env = VecACStateObservation(
        make_vec_env(ENV_ID, n_envs=1, seed=1000 + args.seed), wrapped.checkpoint, one_hot=True
    )
    steps, success = [], []
    for chunk in range(1, args.chunks + 1):
        model.learn(args.chunk, reset_num_timesteps=False, progress_bar=True, tb_log_name="dqn_arm")
        steps.append(args.pretrain_steps + chunk * args.chunk)
        success.append(success_rate(model, eval_env, args.episodes))
        print(f"steps {steps[-1]:7d}  success {success[-1]:.2f}")

    name = "dqn_arm_quick" if args.quick else "dqn_arm"
    write_results(args.out / f"{name}.json", args, steps=steps, success=success)
    plot_success(
        [(steps, success, {"marker": "o"})],
        args.out / f"{name}.png",
        title="DQN + AC-State codes on DistractorArmGoal-v0",
        xlabel="environment steps (incl. pretraining)",
    )
    print(f"wrote {args.out / name}.json and .png")


if __name__ == "__main__":
    main()
