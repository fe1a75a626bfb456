"""A stock env, end to end: MiniGrid pixels with an added exogenous distractor.

``MiniGrid-Empty-6x6-v0`` rendered as a full-grid RGB image (``RGBImgObsWrapper`` +
``ImgObsWrapper``, 48x48), with a distractor panel of the same size beside it: coloured
blocks that drift at random, independently of the agent (exogenous, temporally
correlated noise). Nothing here is specific to ``exo_envs``: ``ACStateObservation``
pretrains an encoder on wrap from random steps, then PPO learns on the codes. Prints
the held-out endo-state accuracy of the codes (agent position and direction, read
from the MiniGrid env, never shown to the learner) and the goal success rate (SB3's
``evaluate_policy``; an Empty grid terminates only at the goal, so the wrapper reports
``info["is_success"] = terminated``). ``--tensorboard DIR`` logs SB3's training curves.

Run:
    python examples/minigrid_distractor.py           # full scale (minutes)
    python examples/minigrid_distractor.py --quick   # seconds, for tests
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import minigrid  # noqa: F401  (registers the MiniGrid envs)
import numpy as np
from goal_success import add_sb3_flags, check_sb3_flags, success_rate  # beside this script
from minigrid.wrappers import ImgObsWrapper, RGBImgObsWrapper
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

from acstate_wrapper import ACStateObservation
from acstate_wrapper.data import collect_random
from acstate_wrapper.metrics import code_to_endo, endo_state_accuracy
from acstate_wrapper.nn.bottleneck import BottleneckConfig
from acstate_wrapper.training.trainer import TrainConfig


class DriftingBlocks(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Put a panel of randomly drifting coloured blocks to the right of each image.

    The blocks move one cell in a random direction every step, whatever the agent does;
    their positions are reported as ``info["exo_state"]`` and the agent's cell and
    direction as ``info["endo_state"]`` (for evaluation only), and reaching the goal
    (the only way an Empty grid terminates) as ``info["is_success"]``.
    """

    def __init__(self, env: gym.Env, n_blocks: int = 3, cell: int = 8) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, n_blocks=n_blocks, cell=cell)
        super().__init__(env)
        height, width, channels = env.observation_space.shape
        self.n_blocks, self.cell, self.cells = n_blocks, cell, height // cell
        self.observation_space = gym.spaces.Box(0, 255, (height, 2 * width, channels), np.uint8)
        self.colours = np.array([[230, 60, 60], [60, 200, 60], [60, 100, 230], [230, 200, 40]])
        self.blocks = np.zeros((n_blocks, 2), dtype=np.int64)

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        self.blocks = self.np_random.integers(self.cells, size=(self.n_blocks, 2))
        return self.observation(obs), self._ground(info)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        steps = np.array([[0, 1], [1, 0], [0, -1], [-1, 0]])
        moves = steps[self.np_random.integers(4, size=self.n_blocks)]
        self.blocks = np.clip(self.blocks + moves, 0, self.cells - 1)
        info = {**self._ground(info), "is_success": bool(terminated)}
        return self.observation(obs), float(reward), terminated, truncated, info

    def _ground(self, info: dict) -> dict:
        base = self.env.unwrapped
        x, y = base.agent_pos
        return {
            **info,
            "endo_state": int((y * base.width + x) * 4 + base.agent_dir),
            "exo_state": self.blocks.flatten().copy(),
        }

    def observation(self, observation: np.ndarray) -> np.ndarray:
        panel = np.zeros_like(observation)
        for index, (row, col) in enumerate(self.blocks):
            rows = slice(row * self.cell, (row + 1) * self.cell)
            cols = slice(col * self.cell, (col + 1) * self.cell)
            panel[rows, cols] = self.colours[index % len(self.colours)]
        return np.concatenate([observation, panel], axis=1)


def make_env() -> gym.Env:
    env = gym.make("MiniGrid-Empty-6x6-v0", max_steps=50)
    env = gym.wrappers.TransformAction(  # turn left, turn right, forward: the moving actions
        env, lambda a: int(a), gym.spaces.Discrete(3)
    )
    return DriftingBlocks(ImgObsWrapper(RGBImgObsWrapper(env, tile_size=8)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--pretrain-steps", type=int, default=20_000)
    parser.add_argument("--train-steps", type=int, default=2500, help="encoder gradient steps")
    parser.add_argument("--rl-steps", type=int, default=20_000, help="PPO steps")
    parser.add_argument("--episodes", type=int, default=20, help="evaluation episodes")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("examples/results"))
    parser.add_argument("--quick", action="store_true", help="tiny budgets, for tests")
    add_sb3_flags(parser)
    args = parser.parse_args()
    check_sb3_flags(parser, args.tensorboard)
    if args.quick:
        args.pretrain_steps, args.train_steps, args.rl_steps, args.episodes = 300, 60, 256, 2
    args.out.mkdir(parents=True, exist_ok=True)

    config = TrainConfig(
        steps=args.train_steps,
        batch_size=32 if args.quick else 256,
        max_k=8,
        seed=args.seed,
        num_threads=1,
        bottleneck=BottleneckConfig(n_codes=80),
    )
    wrapped = ACStateObservation(
        make_env(),
        pretrain_steps=args.pretrain_steps,
        train_config=config,
        seed=args.seed,
        save_dir=args.out / "encoder_minigrid",
    )
    held_out = collect_random(make_env(), 2000, seed=args.seed + 999, progress=False)
    codes, ground = wrapped.model.encode(held_out.observations), held_out.endo_states
    mapping = code_to_endo(codes[:1000], ground[:1000], wrapped.model.n_codes)
    accuracy = endo_state_accuracy(mapping, codes[1000:], ground[1000:])
    print(
        f"held-out endo-state accuracy {accuracy:.3f}, {len(np.unique(codes))} codes for "
        f"{len(np.unique(ground))} visited states"
    )

    checkpoint = wrapped.checkpoint
    venv = make_vec_env(lambda: ACStateObservation(make_env(), checkpoint), 4, seed=args.seed)
    model = PPO(
        "MlpPolicy",
        venv,
        n_steps=128,
        batch_size=128,
        ent_coef=0.01,
        seed=args.seed,
        tensorboard_log=args.tensorboard,
    )
    model.learn(args.rl_steps, progress_bar=True, tb_log_name="ppo_minigrid")
    eval_env = make_vec_env(lambda: ACStateObservation(make_env(), checkpoint), 1, seed=2000)
    success = success_rate(model, eval_env, args.episodes)
    result = {
        "accuracy": accuracy,
        "success": success,
        "steps": args.pretrain_steps + args.rl_steps,
    }
    print(f"PPO on codes: goal success {result['success']:.2f} after {result['steps']} env steps")
    name = "minigrid_distractor_quick" if args.quick else "minigrid_distractor"
    (args.out / f"{name}.json").write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
