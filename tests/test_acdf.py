"""ACDF (issue 16): the exact tabular solver, the cycles and cart envs, the ``acdf``
objective, open-loop planning success and the Markov check."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import exo_envs  # noqa: F401  (registers the ids)
from acstate_wrapper.data import collect_random
from acstate_wrapper.exact_losses import (
    cells,
    counted_joints,
    endo_chain,
    flip_noise,
    partition_losses,
    population_joints,
    product_chain,
    random_policy_trajectory,
    sampled_success,
    set_partitions,
    solve,
    stationary_distribution,
    verdict,
)
from acstate_wrapper.markov_check import (
    MIN_HISTORY_GAIN,
    MIN_TWO_STEP_EXCESS,
    CodedSteps,
    history_gain,
    markov_check,
)
from acstate_wrapper.metrics import tabular_inverse_loss
from acstate_wrapper.nn.bottleneck import BottleneckConfig
from acstate_wrapper.planning.latent_mdp import LatentMDP
from acstate_wrapper.planning.open_loop import open_loop_success, plan_actions
from acstate_wrapper.training.objectives import (
    OBJECTIVES,
    PairBatch,
    encode_pair,
    latent_forward_loss,
    multi_step_inverse,
)
from acstate_wrapper.training.trainer import TrainConfig, model_config_for, train
from exo_envs.cycles.constructions import CONSTRUCTIONS

NOISY = flip_noise(0.25)


def _verdicts(solution, objective):
    return [(c.verdict, c.n_cells) for c in solution.rows(objective)]


# ------------------------------------------------------------------ exact solver
def test_set_partitions_are_the_bell_numbers_of_distinct_partitions():
    assert [len(set_partitions(n)) for n in range(1, 8)] == [1, 2, 5, 15, 52, 203, 877]
    five = set_partitions(5)
    assert len({tuple(row) for row in five}) == 52
    with pytest.raises(ValueError, match=r"1\.\.10 states"):
        set_partitions(11)


def test_periodic_ac_state_ties_at_every_k_and_acdf_is_right_from_k2():
    chain = product_chain(CONSTRUCTIONS["periodic"](), NOISY)  # 10 observation states
    solution = solve(chain, max_k=3)
    assert solution.n_partitions == 115_975
    assert _verdicts(solution, "acstate") == [("wrong", 3)] * 3
    lifted = [[0, 5], [1, 2, 6, 7], [3, 4, 8, 9]]  # {0}, {1, 2}, {3, 4} for either bit
    for choice in solution.rows("acstate"):
        assert lifted in choice.partitions
        assert choice.truth_loss == pytest.approx(choice.loss, abs=1e-12)  # an exact tie
    assert _verdicts(solution, "acdf") == [("wrong", 4), ("correct", 5), ("correct", 5)]
    assert solution.first_correct_k("acdf") == 2 and solution.first_correct_k("acstate") is None


def test_single_prime_needs_k7_for_ac_state_and_k1_for_acdf():
    chain = product_chain(CONSTRUCTIONS["single_prime"](), NOISY)
    solution = solve(chain, max_k=7)
    assert [c.verdict for c in solution.rows("acstate")] == ["wrong"] * 6 + ["correct"]
    assert solution.first_correct_k("acstate") == 7
    assert solution.first_correct_k("acdf") == 1


def test_double_prime_thresholds_on_the_hidden_states():
    """AC-State: wrong up to K=16, right from 17 (the issue: wrong at 15, right at 20);
    ACDF: the merged loops are a deterministic model up to K=12, right from 13."""
    solution = solve(endo_chain(CONSTRUCTIONS["double_prime"]()), max_k=17)
    assert [c.verdict for c in solution.rows("acstate")] == ["wrong"] * 16 + ["correct"]
    acdf = solution.rows("acdf")
    assert [c.verdict for c in acdf] == ["wrong"] * 12 + ["correct"] * 5
    # K=12: the two loops laid on each other, a deterministic 5-cycle
    assert acdf[11].partitions == [[[0, 5], [1, 6], [2, 7], [3, 8], [4, 9]]]


def test_noise_blind_encoders_lose_the_same_on_the_endogenous_chain():
    table = CONSTRUCTIONS["single_prime"]()
    noisy, plain = product_chain(table, NOISY), endo_chain(table)
    labels = np.array([[0, 1, 1, 2, 2], [0, 1, 2, 3, 4], [0, 0, 1, 1, 2]])
    inv_noisy, fwd_noisy = partition_losses(population_joints(noisy, 4), np.tile(labels, 2))
    inv_plain, fwd_plain = partition_losses(population_joints(plain, 4), labels)
    np.testing.assert_allclose(inv_noisy, inv_plain, atol=1e-12)
    np.testing.assert_allclose(fwd_noisy, fwd_plain, atol=1e-12)


def test_partition_losses_agree_with_tabular_inverse_loss_and_solve():
    table = CONSTRUCTIONS["periodic"]()
    chain = endo_chain(table)
    mu = stationary_distribution(chain)
    np.testing.assert_allclose(mu, [1 / 3, 1 / 6, 1 / 6, 1 / 6, 1 / 6])
    labels = np.array([0, 1, 1, 2, 2])
    inverse, forward = partition_losses(population_joints(chain, 3), labels[None])
    for k in (1, 2, 3):
        assert inverse[0, k - 1] == pytest.approx(tabular_inverse_loss(table, labels, k, mu))
    # {1, 2} goes on to {1, 2} (from 1) or {0} (from 2): not Markov, H = 2/3 log 2
    assert forward[0] == pytest.approx(2 / 3 * np.log(2))
    _, markov = partition_losses(population_joints(chain, 1), np.array([[0, 1, 2, 1, 2]]))
    assert markov[0] == pytest.approx(0.0, abs=1e-12)  # {0} -> {1, 3} -> {2, 4} -> {0}
    solution = solve(chain, max_k=3)
    chosen = solution.rows("acstate")[2]
    assert chosen.loss == pytest.approx(inverse[0, :3].mean())


def test_verdicts_and_cells():
    truth = np.array([0, 1, 2, 0, 1, 2])
    assert verdict(np.array([5, 7, 9, 5, 7, 9]), truth) == "correct"
    assert verdict(np.array([0, 1, 2, 3, 1, 2]), truth) == "too fine"
    assert verdict(np.array([0, 0, 2, 0, 0, 2]), truth) == "wrong"
    assert cells(np.array([3, 3, 1, 2])) == [[0, 1], [2], [3]]


def test_sampled_data_reproduce_the_periodic_failure_and_fix():
    """The paper's numerical experiment: 400 transitions per trajectory suffice."""
    chain = product_chain(CONSTRUCTIONS["periodic"](), NOISY)
    rates = sampled_success(chain, max_k=2, steps=400, trials=2, seed=0)
    assert rates["acstate"] == [0.0, 0.0]
    assert rates["acdf"][1] == 1.0


def test_counted_joints_count_every_horizon_from_the_same_steps():
    chain = endo_chain(CONSTRUCTIONS["single_prime"]())
    states, actions = random_policy_trajectory(chain, 200, np.random.default_rng(0))
    counts = counted_joints(states, actions, 5, 2, max_k=3)
    assert counts.shape == (3, 2, 5, 5) and (counts.sum(axis=(1, 2, 3)) == 198).all()
    with pytest.raises(ValueError, match="too short"):
        counted_joints(states[:3], actions[:2], 5, 2, max_k=3)


# ------------------------------------------------------------------ envs
@pytest.mark.parametrize("construction", sorted(CONSTRUCTIONS))
def test_cycles_env_matches_its_construction(construction):
    env_id = {
        "periodic": "ExoEnvs/PeriodicCycles-v0",
        "single_prime": "ExoEnvs/SinglePrimeCycles-v0",
        "double_prime": "ExoEnvs/DoublePrimeCycles-v0",
    }[construction]
    env = gym.make(env_id)
    table = env.unwrapped.endo_transition_table()
    np.testing.assert_array_equal(table, CONSTRUCTIONS[construction]())
    traj = collect_random(env, 4000, seed=0, progress=False)
    n = len(table)
    np.testing.assert_array_equal(traj.observations[:, :n].argmax(1), traj.endo_states)
    np.testing.assert_array_equal(traj.observations[:, n], traj.exo_states)
    steps = traj.horizon > 0  # not across the resets that start each part of the run
    np.testing.assert_array_equal(
        table[traj.endo_states[:-1], traj.actions][steps], traj.endo_states[1:][steps]
    )
    flips = np.mean((traj.exo_states[1:] != traj.exo_states[:-1])[steps])
    assert 0.22 < flips < 0.28  # flips with probability 0.25 each step
    _, info = env.reset(seed=0, options={"endo_state": n - 1})
    assert info["endo_state"] == n - 1
    with pytest.raises(ValueError, match="endo_state"):
        env.reset(options={"endo_state": n})


def test_cart_ring_jumps_and_distractors():
    env = gym.make("ExoEnvs/PeriodicCart-v0", obs_type="grid")
    table = env.unwrapped.endo_transition_table()
    jumps = (6, 5, 0, 1, 6, 3, 4, 3)
    for j, target in enumerate(jumps):
        assert table[5 * j, 1] == (5 * target + 1) % 40 and table[5 * j, 0] == 5 * j + 1
    assert (
        table[np.arange(40) % 5 != 0] == (np.arange(40)[np.arange(40) % 5 != 0, None] + 1) % 40
    ).all()
    obs, info = env.reset(seed=3, options={"endo_state": 12})
    assert obs.shape == (11, 99) and (obs == 255).sum() == 9  # one cart per ring
    assert obs[2, 10] == 255 and info["endo_state"] == 12
    moved = []
    for _ in range(30):
        previous = info["exo_state"]
        obs, _, _, _, info = env.step(0)
        moved.append(info["exo_state"] != previous)
    assert np.all(np.any(moved, axis=0))  # every distractor moves on its own
    with pytest.raises(ValueError, match="endo_state"):
        env.reset(options={"endo_state": 40})
    with pytest.raises(ValueError, match="jumps"):
        gym.make("ExoEnvs/PeriodicCart-v0", jumps=[0, 1])
    pixels = gym.make("ExoEnvs/PeriodicCart-v0")
    assert pixels.observation_space.shape == (44, 396, 3)


# ------------------------------------------------------------------ the acdf objective
def _cycles_run(samples: int, seed: int = 0):
    env = gym.make("ExoEnvs/PeriodicCycles-v0")
    return env, collect_random(env, samples, seed=seed, progress=False)


def test_acdf_objective_adds_the_latent_forward_loss():
    from acstate_wrapper.nn.model import ACStateModel

    env, traj = _cycles_run(300)
    config = TrainConfig(objective="acdf", max_k=2, bottleneck=BottleneckConfig(n_codes=8))
    model = ACStateModel(model_config_for(traj, config, env.observation_space))
    assert OBJECTIVES["acdf"].head == "latent_forward" and model.head is not None
    t = np.arange(64)
    batch = PairBatch(
        now=torch.from_numpy(traj.observations[t]),
        later=torch.from_numpy(traj.observations[t + 1]),
        actions=torch.from_numpy(traj.actions[t]),
        k=torch.ones(64, dtype=torch.long),
    )
    torch.manual_seed(0)
    before = OBJECTIVES["acdf"](model, batch)
    assert float(before["forward"]) == 0.0  # no codes yet: the warm-up is AC-State's
    model.quantizer.initialise(model.features(batch.now))
    terms = OBJECTIVES["acdf"](model, batch)
    model.eval()  # no noise: the inverse part is the AC-State loss exactly
    now, later = encode_pair(model, batch)
    forward = latent_forward_loss(model, now, later, batch)
    inverse = multi_step_inverse(model, batch)["inverse"]
    with torch.no_grad():
        evaluated = OBJECTIVES["acdf"](model, batch)
    assert float(evaluated["inverse"]) == pytest.approx(float(inverse.detach()), rel=1e-5)
    assert float(evaluated["forward"]) == pytest.approx(float(forward.detach()), rel=1e-5)
    assert float(forward.detach()) > 0 and {"kl", "commitment"} <= set(terms)
    model.train()
    terms["forward"].backward()  # the forward term reaches the encoder through f(x_t)
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.encoder.parameters())


def test_acdf_trains_end_to_end_on_a_small_sampled_case():
    env, traj = _cycles_run(400)
    config = TrainConfig(
        objective="acdf",
        max_k=2,
        warmup_k=2,
        steps=120,
        batch_size=64,
        eval_every=20,
        finetune_lr=1.0,
        kl_weight=3e-3,
        bottleneck=BottleneckConfig(n_codes=16),
    )
    result = train(traj, config, env.observation_space, progress=False)
    assert result.history and np.isfinite(result.history[-1]["val_loss"])
    codes = result.model.encode(traj.observations)
    assert codes.shape == (401,) and len(np.unique(codes)) >= 3


# ------------------------------------------------------------------ planning success
RING = np.array([[1, 0], [2, 1], [3, 2], [0, 3]])  # 4 states: action 0 moves on, 1 stays


def _walk(table, steps, seed=0):
    rng = np.random.default_rng(seed)
    states, actions = [0], rng.integers(2, size=steps)
    for a in actions:
        states.append(int(table[states[-1], a]))
    return np.array(states), actions


def test_open_loop_success_on_a_hand_built_latent_mdp():
    states, actions = _walk(RING, 400)
    true_mdp = LatentMDP.from_codes(states, actions, 4, 2)
    starts, goals = np.array([0, 1, 3, 2]), np.array([2, 0, 3, 1])
    assert plan_actions(true_mdp, 3, 1) == [0, 0]
    assert open_loop_success(true_mdp, RING, starts, goals, starts, goals) == 1.0
    # merge states 0 and 2 into code 0 (1 -> code 1, 3 -> code 2): the code-0 -> code-1
    # edge is right from state 0 but, from state 2, "move on" reaches 3, not 1
    merged_codes = np.array([0, 1, 0, 2])
    mdp = LatentMDP.from_codes(merged_codes[states], actions, 3, 2)
    codes_s, codes_g = merged_codes[starts], merged_codes[goals]
    # trials: 0->2 plans [] (same code): fails; 1->0 plans [0] reaching 2: fails;
    # 3->3 plans []: succeeds; 2->1 plans [0] reaching 3: fails
    assert open_loop_success(mdp, RING, starts, goals, codes_s, codes_g) == 0.25
    # a goal code with no path counts as a failure
    lonely = LatentMDP.from_codes(np.array([0, 1]), np.array([0]), 3, 2)
    assert plan_actions(lonely, 0, 2) is None
    assert open_loop_success(lonely, RING, np.array([0]), np.array([2]), [0], [2]) == 0.0
    with pytest.raises(ValueError, match="one entry per trial"):
        open_loop_success(mdp, RING, starts, goals[:2], codes_s, codes_g)


# ------------------------------------------------------------------ Markov check
def test_markov_check_flags_the_ac_state_encoder_and_suggests_acdf():
    table = CONSTRUCTIONS["periodic"]()
    states, actions = _walk(table, 3000, seed=1)
    truth = markov_check(states, actions)
    assert truth.markov and truth.determinism == 1.0
    merged = np.array([0, 1, 2, 1, 2])[states]  # {0}, {1, 3}, {2, 4}: too coarse, but
    assert markov_check(merged, actions).markov  # deterministic: the check cannot see it
    tied = np.array([0, 1, 1, 2, 2])[states]  # AC-State's exact choice: {0}, {1,2}, {3,4}
    report = markov_check(tied, actions)
    assert not report.markov and report.determinism < 0.8
    assert report.split_pairs[0].code in (1, 2) and "--objective acdf" in report.message()
    probs = LatentMDP.from_codes(tied, actions, 3, 2).transition_probs()
    assert markov_check(tied, actions, forward_probs=probs).forward_loss > 0.3
    assert "looks Markov" in truth.message()


def test_markov_check_says_when_it_cannot_tell():
    codes = np.arange(41) % 20  # 20 codes, each (code, action) pair seen twice at most
    report = markov_check(codes, np.zeros(40, dtype=np.int64))
    assert report.markov is None and report.transitions == 0
    assert "could not tell" in report.message() and "20 times" in report.message()
    assert markov_check(codes, np.zeros(40, dtype=np.int64), min_count=2).markov


def test_markov_check_counts_next_codes_on_the_training_codes():
    """Many codes for a short held-out run: the held-out block alone sees no pair often
    enough, the training codes' counted successors judge every held-out transition."""
    rng = np.random.default_rng(0)
    ring = np.arange(4001) % 50  # 50 codes, one action: 80 visits a pair in training
    train_actions = np.zeros(4000, dtype=np.int64)
    held = np.arange(201) % 50
    wrong = rng.random(201) < 0.3  # codes that change at random on 30% of held-out frames
    held[wrong] = rng.integers(50, size=int(wrong.sum()))
    actions = np.zeros(200, dtype=np.int64)
    alone = markov_check(held, actions, n_codes=50)
    assert alone.markov is None and alone.transitions == 0
    fitted = CodedSteps.along(ring, train_actions)
    report = markov_check(held, actions, n_codes=50, fitted=fitted)
    assert report.markov is False and report.transitions == 200
    assert 0.3 < report.determinism < 0.7 and report.on_training
    assert "most often in the training run" in report.message()
    worst = report.split_pairs[0]
    assert worst.top_share < 1 and sum(worst.successors.values()) == worst.count
    # right codes in both runs: every held-out transition follows the training codes
    clean = markov_check(np.arange(201) % 50, actions, n_codes=50, fitted=fitted)
    assert clean.markov and clean.determinism == 1.0 and clean.transitions == 200


def _slippery_ring(steps, seed=0):
    """A 6-state ring: action 0 moves on (or slips and stays, 30%), action 1 moves back."""
    rng = np.random.default_rng(seed)
    states, actions = [0], rng.integers(2, size=steps)
    for a in actions:
        move = (1 if a == 0 else -1) if rng.random() > 0.3 else 0
        states.append((states[-1] + move) % 6)
    return np.array(states), actions


def test_markov_check_tells_merged_states_from_stochastic_dynamics():
    states, actions = _slippery_ring(6000)
    fitted = CodedSteps.along(states[:4001], actions[:4000])
    truth = markov_check(states[4000:], actions[4000:], fitted=fitted)
    assert truth.markov is False  # slips spread the next codes
    assert not truth.merges_states and truth.history_gain < MIN_HISTORY_GAIN
    assert "predicts no more of them" in truth.message()
    assert "--objective acdf" not in truth.message()
    merged = np.array([0, 1, 2, 0, 4, 5])[states]  # 0 and 3: next codes 1 or 4 by history
    report = markov_check(
        merged[4000:], actions[4000:], fitted=CodedSteps.along(merged[:4001], actions[:4000])
    )
    assert report.merges_states and report.history_gain > 0.05
    assert "predicts more of them" in report.message() and "--objective acdf" in report.message()


def test_markov_check_tells_codes_that_change_at_random_from_stochastic_dynamics():
    """Slips spread a ring's next codes and so do frames coded at random; only the latter
    land two steps on where the one-step counts, composed, predict less often."""
    states, actions = _slippery_ring(6000)
    fitted = CodedSteps.along(states[:4001], actions[:4000])
    truth = markov_check(states[4000:], actions[4000:], fitted=fitted)
    assert not truth.markov and not truth.changes_at_random
    assert truth.two_step.excess < MIN_TWO_STEP_EXCESS and truth.two_step.transitions == 1999
    rng = np.random.default_rng(1)
    ring = np.r_[0, np.cumsum(np.where(actions == 0, 1, -1))] % 6  # no slips
    wrong = rng.random(len(ring)) < 0.1  # 10% of the frames, in both runs
    noisy = np.where(wrong, rng.integers(6, size=len(ring)), ring)
    report = markov_check(
        noisy[4000:], actions[4000:], fitted=CodedSteps.along(noisy[:4001], actions[:4000])
    )
    assert not report.markov and not report.merges_states and report.changes_at_random
    assert report.two_step.excess > 0.05
    assert "the codes change at random" in report.message()
    assert "stochastic dynamics do not" in report.message()
    assert "(stochastic dynamics) or codes" in truth.message()


def _cliff_walk(steps, seed=0, slips=False):
    """A 31-state line: actions 0 and 1 move on (with ``slips``, two cells half the time),
    action 2 falls back to 0, so state s is seen about (2/3)^s as often as the start."""
    rng = np.random.default_rng(seed)
    states, actions = [0], rng.integers(3, size=steps)
    for a in actions:
        step = 1 + int(slips and rng.random() < 0.5)
        states.append(0 if a == 2 else min(states[-1] + step, 30))
    return np.array(states), actions, rng


def test_markov_check_weighs_the_codes_of_rarely_seen_states_apart():
    """Frames of the far, rarely seen cells coded as their neighbour's: too few to move the
    determinism figure, but their pairs' transitions spread where the others' do not."""

    def check(codes, actions):
        fitted = CodedSteps.along(codes[:16001], actions[:16000])
        return markov_check(codes[16000:], actions[16000:], fitted=fitted)

    states, actions, rng = _cliff_walk(20_000)
    truth = check(states, actions)
    assert truth.markov and truth.rarely_seen.transitions > 100
    assert truth.rarely_seen.determinism == 1.0 and not truth.rarely_seen.spread
    assert "rarely seen" not in truth.message()
    far = (states >= 10) & (rng.random(len(states)) < 0.2)
    report = check(np.where(far, states - 1, states), actions)
    assert report.markov and report.determinism > 0.99  # the common pairs pass
    rare = report.rarely_seen
    assert rare.spread and rare.determinism < 0.9 and rare.reference > 0.99
    assert "codes of rarely seen states are not consistent" in report.message()
    assert "collect more samples" in report.message()
    # slips spread every pair: the rarely seen ones no more than the others
    slippery = check(*_cliff_walk(20_000, slips=True)[:2])
    assert not slippery.markov and not slippery.rarely_seen.spread
    # a pair seen once cannot spread: with none seen twice there is nothing to weigh, and
    # without the training codes nothing is weighed either
    ring, still = np.arange(41) % 40, np.zeros(40, np.int64)
    assert markov_check(ring, still, fitted=CodedSteps.along(ring, still)).rarely_seen is None
    assert markov_check(states, actions).rarely_seen is None


def test_history_gain_counts_only_transitions_with_a_step_before():
    states, actions = _walk(CONSTRUCTIONS["periodic"](), 2000, seed=2)
    tied = np.array([0, 1, 1, 2, 2])[states]  # AC-State's tie: {1, 2} and {3, 4} merged
    steps = CodedSteps.along(tied, actions)
    assert history_gain(steps, steps, n_actions=2) > MIN_HISTORY_GAIN
    valid = np.ones(2000, bool)
    valid[1::2] = False  # no transition has its step before counted
    assert history_gain(steps, CodedSteps.along(tied, actions, valid), 2) is None
    # training codes with no step before anything: the pair alone predicts, no gain
    lonely = CodedSteps.along(tied, actions, valid)
    assert history_gain(lonely, steps, n_actions=2) == 0.0
    with pytest.raises(ValueError, match=r"codes\[T\+1\] and actions\[T\]"):
        CodedSteps.along(tied[:-1], actions)
