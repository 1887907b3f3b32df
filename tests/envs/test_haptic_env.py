import warnings

import gymnasium as gym
import numpy as np
import pytest

import graspmoduli.envs  # noqa: F401
from graspmoduli.envs import ENV_ID, HapticExplorationEnv
from graspmoduli.errors import InvalidArgumentError


def _checker_warnings(caught):
    return [str(w.message) for w in caught if not issubclass(w.category, DeprecationWarning)]


def test_gymnasium_and_sb3_checkers_pass_without_warnings():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(ENV_ID, touches=3)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
        sb3_check_env(HapticExplorationEnv(touches=3), warn=True)
    assert _checker_warnings(caught) == []


def test_same_seed_same_episode():
    def run(seed):
        env = HapticExplorationEnv(touches=4)
        obs, info = env.reset(seed=seed)
        out = [obs]
        rewards = []
        for a in (3, 17, 40, 3):
            obs, r, term, trunc, _ = env.step(a)
            out.append(obs)
            rewards.append(r)
        assert term and not trunc
        return info["object"], np.array(out), rewards

    a, b, c = run(7), run(7), run(8)
    assert a[0] == b[0] and np.array_equal(a[1], b[1]) and a[2] == b[2]
    assert not np.array_equal(a[1], c[1])


def test_reset_is_start_episode_and_the_observation_is_the_explorers():
    from graspmoduli.exploration import load_object_set, start_episode

    env = HapticExplorationEnv(object_set="heldout", touches=3)
    objects = load_object_set("heldout")
    for seed in (0, 4):
        obs, info = env.reset(seed=seed)
        ex = start_episode(objects, np.random.default_rng(seed), touches=3)
        assert info["object"] == ex.obj.name and np.array_equal(env.explorer.obj.mesh.vertices, ex.obj.mesh.vertices)
        assert np.array_equal(obs, ex.observation_vector())
        for a in (5, 30, 5):
            obs, *_ = env.step(a)
            ex.touch(a)
            assert np.array_equal(obs, ex.observation_vector())


@pytest.mark.slow
def test_random_soak_2000_steps_finite():
    env = gym.make(ENV_ID, touches=10)
    env.action_space.seed(0)
    obs, _ = env.reset(seed=0)
    returns, ret = [], 0.0
    for _ in range(2000):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        assert np.isfinite(obs).all() and env.observation_space.contains(obs) and np.isfinite(r)
        ret += r
        if term or trunc:
            returns.append(ret)
            ret = 0.0
            obs, _ = env.reset()
    assert len(returns) == 200
    # the return is the fraction of the initial proxy error removed: positive on average, below 1
    assert 0.0 < np.mean(returns) < 1.0


def test_variance_reward_and_info():
    env = HapticExplorationEnv(touches=2, reward="variance", chamfer=True)
    _, info = env.reset(seed=1)
    assert {"object", "variance_error", "chamfer_m", "proxy_error_m"} <= set(info)
    _, r, _, _, info = env.step(0)
    assert np.isfinite(r) and info["chamfer_m"] > 0


def test_bad_input():
    env = HapticExplorationEnv(touches=2)
    with pytest.raises(InvalidArgumentError, match="reset"):
        env.step(0)
    env.reset(seed=0)
    for bad in (48, -1, 2.5, np.array([1, 2])):
        with pytest.raises(InvalidArgumentError, match="action must be"):
            env.step(bad)
    env.step(np.int64(1))
    env.step(2)
    with pytest.raises(InvalidArgumentError, match="episode is over"):
        env.step(0)
    with pytest.raises(InvalidArgumentError, match="touches"):
        HapticExplorationEnv(touches=0)
    with pytest.raises(InvalidArgumentError, match="reward"):
        HapticExplorationEnv(reward="chamfer")
    from graspmoduli.exploration import ObjectSetError

    with pytest.raises(ObjectSetError):
        HapticExplorationEnv(object_set="nonexistent_set")


@pytest.mark.slow
def test_tiny_ppo_run_learns_and_the_policy_loads(tmp_path, monkeypatch):
    from stable_baselines3 import PPO

    monkeypatch.setenv("SB3_LOGDIR", str(tmp_path / "sb3"))  # SB3's default logger folder, not /tmp/SB3-<date>

    from graspmoduli.exploration import make_strategy
    from graspmoduli.exploration.policy import CandidateScorerPolicy

    env = HapticExplorationEnv(touches=4)
    model = PPO(CandidateScorerPolicy, env, n_steps=64, batch_size=32, n_epochs=2, seed=0, device="cpu")
    model.learn(total_timesteps=256)
    path = tmp_path / "tiny.zip"
    model.save(str(path))
    strat = make_strategy(path)
    obs, _ = env.reset(seed=3)
    a = strat.choose(env.explorer, obs)
    assert 0 <= a < 48 and a == strat.choose(env.explorer)  # the explorer's own observation is the env's
    # the scorer gives one logit per candidate, from the same network for all
    import torch

    logits = model.policy.mlp_extractor.forward_actor(torch.as_tensor(obs)[None])
    assert logits.shape == (1, 48)


@pytest.mark.slow
def test_grasp_task_episode_reward_reuse_and_seeds(tmp_path):
    """The grasp task: the explorer is aimed at the library's first grasp on the view; the observation is the
    explorer's grasp-task vector; the reward is the grasp error's decrease over its start value (at least 1 mm); a
    start is reused only by unseeded resets; the same seed gives the same start; a grasp-task policy acts on it."""
    from stable_baselines3 import PPO

    from graspmoduli.exploration import make_strategy, observation_size
    from graspmoduli.exploration.policy import CandidateScorerPolicy

    env = HapticExplorationEnv(object_set="heldout", task="grasp", touches=2, reuse_starts=2)
    assert env.observation_space.shape == (observation_size(48, "grasp"),)
    obs0, info = env.reset(seed=3)
    assert env.observation_space.contains(obs0) and np.array_equal(obs0, env.explorer.observation_vector("grasp"))
    assert info["prototype"] and info["grasp_error_m"] == pytest.approx(env.explorer.grasp_error())
    assert env.explorer.n_contacts >= 2 and env.explorer.target_truth.shape == (env.explorer.n_contacts, 3)
    e0 = e = info["grasp_error_m"]
    for a in (int(np.argmax(env.explorer.grasp_gain())), 11):
        obs, r, term, _, info = env.step(a)
        assert r == pytest.approx((e - info["grasp_error_m"]) / max(e0, 1e-3), rel=1e-9, abs=1e-12)
        e = info["grasp_error_m"]
    assert term
    obs1, info1 = env.reset()  # reused: the same start, untouched
    assert np.array_equal(obs1, obs0) and info1["grasp_error_m"] == e0 and env.explorer.touched == []
    assert env.reset()[1]["grasp_error_m"] != e0  # two uses: the next start is drawn afresh
    again = HapticExplorationEnv(object_set="heldout", task="grasp", touches=2)
    assert np.array_equal(again.reset(seed=3)[0], obs0)  # the same seed, the same start

    model = PPO(CandidateScorerPolicy, env, policy_kwargs={"per_candidate": 6}, n_steps=8, batch_size=8,
                n_epochs=1, seed=0, device="cpu")
    path = tmp_path / "grasp_tiny.zip"
    model.save(str(path))
    strat = make_strategy(path)
    assert strat.task == "grasp" and make_strategy("touch_ppo").task == "shape"
    a = strat.choose(again.explorer)
    assert 0 <= a < 48 and a == strat.choose(again.explorer, again.explorer.observation_vector("grasp"))


def test_grasp_task_bad_input():
    with pytest.raises(InvalidArgumentError, match="task"):
        HapticExplorationEnv(task="grip")
    with pytest.raises(InvalidArgumentError, match="grasp error"):
        HapticExplorationEnv(task="grasp", reward="variance")
    with pytest.raises(InvalidArgumentError, match="reuse_starts"):
        HapticExplorationEnv(reuse_starts=0)
    with pytest.raises(InvalidArgumentError, match="spread_weight"):
        HapticExplorationEnv(task="grasp", spread_weight=-1.0)
    from stable_baselines3 import PPO

    from graspmoduli.exploration.policy import CandidateScorerPolicy

    with pytest.raises(InvalidArgumentError, match="per_candidate"):  # a grasp-task env needs 6 features
        PPO(CandidateScorerPolicy, HapticExplorationEnv(touches=2), policy_kwargs={"per_candidate": 6}, device="cpu")
    from graspmoduli.exploration import make_strategy
    from graspmoduli.exploration.strategies import refuse_grasp_rules

    for rule in ("grasp_variance", "grasp_ppo"):
        with pytest.raises(InvalidArgumentError, match="--touch-rule"):
            refuse_grasp_rules(make_strategy(rule), "explore")
    refuse_grasp_rules(make_strategy("touch_ppo"), "explore")
