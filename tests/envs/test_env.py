"""The Gymnasium environments: API conformance, determinism, episode logic, bad input."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import cfrs.envs
from cfrs.envs import ENV_IDS
from cfrs.envs.cell_env import CRITIC_STATE_KEY, STATE_DIM, STATE_FIELDS, state_layout
from cfrs.envs.simulation import StepInfo

INFO_KEYS = {
    "e_pos",
    "e_rot",
    "r_pos",
    "r_lim",
    "d_min",
    "r_aff",
    "collision",
    "is_success",
    "phase",
    "stage",
    "reward_terms",
}


def make(env_id="cfrs/TextileReach-v0", **kwargs):
    return gym.make(env_id, **kwargs)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_check_env_state(env_id):
    env = make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    assert env.spec.max_episode_steps == 2000


@pytest.mark.render
@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("renderer", ["egl", "raycast"])
def test_check_env_rgbd(env_id, renderer):
    env = make(env_id, obs_mode="rgbd", camera_width=32, camera_height=24, renderer=renderer)
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert obs["depth"].dtype == np.uint16 and obs["depth"].shape == (3, 24, 32)
    valid = obs["depth"][obs["depth"] > 0]
    assert 500 <= valid.min() and valid.max() <= 4500  # Kinect range, mm
    assert ("rgb" in obs) == (renderer == "egl")
    if renderer == "egl":
        assert obs["rgb"].shape == (3, 24, 32, 3) and obs["rgb"].std() > 5


def test_registry_lists_every_id():
    assert set(ENV_IDS) <= set(gym.registry)
    assert len(ENV_IDS) == 8  # four segments in each of the two cells
    cells = {gym.spec(i).kwargs.get("cell", "paper") for i in ENV_IDS}
    assert cells == {"paper", "cluttered"}
    assert all(gym.spec(i).kwargs.get("cell") == "cluttered" for i in ENV_IDS if "Cluttered" in i)
    cfrs.envs.register_envs()  # idempotent


def rollout(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    rewards = []
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append(obs)
        rewards.append(r)
        if term or trunc:
            break
    return np.array(out), np.array(rewards)


@pytest.mark.parametrize("env_id", ["cfrs/TextileReach-v0", "cfrs/TextileFull-v0"])
def test_same_seed_same_trajectory(env_id):
    actions = np.random.default_rng(0).uniform(-1, 1, (40, 6))
    o1, r1 = rollout(make(env_id, n_obstacles=5), 123, actions)
    o2, r2 = rollout(make(env_id, n_obstacles=5), 123, actions)
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(r1, r2)
    o3, _ = rollout(make(env_id, n_obstacles=5), 124, actions)
    assert not np.array_equal(o1[0], o3[0])


def test_state_vector_layout_and_info():
    env = make(n_obstacles=4)
    obs, info = env.reset(seed=5)
    assert obs.shape == (STATE_DIM,) == (63,)
    assert sum(n for _, n, _ in STATE_FIELDS) == 63
    idx = state_layout()
    u = env.unwrapped
    np.testing.assert_allclose(obs[idx["q"]], u.sim.qpos_arm(), atol=1e-6)
    np.testing.assert_allclose(obs[idx["goal_pos"]], u.layout.pregrasp_pose().pos, atol=1e-6)
    np.testing.assert_allclose(
        obs[idx["goal_delta"]], obs[idx["goal_pos"]] - obs[idx["tcp_pos"]], atol=1e-6
    )
    assert obs[idx["e_pos"]][0] == pytest.approx(info["e_pos"], abs=1e-6)
    assert obs[idx["stage"]].tolist() == [1, 0, 0]
    assert obs[idx["phase"]].sum() == pytest.approx(1.0)
    _, r, _, _, info = env.step(np.zeros(6))
    assert INFO_KEYS <= set(info)
    assert isinstance(info["collision"], bool) and isinstance(info["is_success"], bool)
    assert info["phase"] in ("start", "avoid", "align") and info["stage"] == "reach"
    terms = info["reward_terms"]
    assert r == pytest.approx(terms["step"] + terms["terminal"])
    assert 0.0 <= info["r_pos"] <= 1 and 0.0 <= info["r_lim"] <= 1 and 0.0 <= info["r_aff"] <= 1


@pytest.mark.parametrize("action_mode", ["joint", "tcp_leg"])
def test_state_observation_of_an_image_env_is_its_state_vector(action_mode):
    """The rgbd env's `state_observation()` equals the state env's observation along the same
    seeded trajectory (in tcp_leg's leg frame too): what a distillation teacher reads."""
    kwargs = {"action_mode": action_mode, "phase_goals": True}
    state_env = make(**kwargs)
    image_env = make(obs_mode="rgbd", renderer="raycast", camera_width=8, camera_height=8, **kwargs)
    obs, _ = state_env.reset(seed=7)
    image_env.reset(seed=7)
    actions = np.random.default_rng(1).uniform(-1, 1, (6, 6))
    for action in actions:
        np.testing.assert_array_equal(image_env.unwrapped.state_observation(), obs)
        obs, *_ = state_env.step(action)
        image_env.step(action)
    np.testing.assert_array_equal(image_env.unwrapped.state_observation(), obs)
    with pytest.raises(RuntimeError, match="reset"):
        make().unwrapped.state_observation()


def test_state_observation_can_hold_the_obstacle_set_of_an_image_env():
    """A teacher trained on the whole obstacle set reads it from an image env that has
    none: `state_observation(obstacles="all")` equals the observation of a state env with
    obstacles "all" on the same seeded layout (in tcp_leg's frame), and the image env's own
    view stays the localized one."""
    kwargs = {"action_mode": "tcp_leg", "phase_goals": True, "n_obstacles": 5}
    state_env = make(obstacles="all", **kwargs)
    image_env = make(obs_mode="rgbd", renderer="raycast", camera_width=8, camera_height=8, **kwargs)
    obs, _ = state_env.reset(seed=3)
    image_env.reset(seed=3)
    for action in np.random.default_rng(2).uniform(-1, 1, (4, 6)):
        np.testing.assert_array_equal(image_env.unwrapped.state_observation("all"), obs)
        assert image_env.unwrapped.state_observation().shape == (STATE_DIM,)
        obs, *_ = state_env.step(action)
        image_env.step(action)
    assert obs.shape == (STATE_DIM + 90,)
    with pytest.raises(ValueError, match=r"obstacles must be one of.*'some'"):
        image_env.unwrapped.state_observation("some")


@pytest.mark.parametrize("renderer", ["raycast", "egl"])
def test_blank_cameras_zero_every_pixel_and_change_nothing_else(renderer):
    """`blank_cameras`: every depth (and RGB) pixel is 0, the joints, stage and route are
    those of the same env with cameras, along the same seeded trajectory."""
    kwargs = {"obs_mode": "rgbd", "renderer": renderer, "camera_width": 16, "camera_height": 16}
    seeing = make(phase_goals=True, **kwargs)
    blind = make(phase_goals=True, blank_cameras=True, **kwargs)
    assert blind.observation_space == seeing.observation_space
    obs, _ = seeing.reset(seed=4)
    dark, _ = blind.reset(seed=4)
    assert obs["depth"].any()
    for action in np.random.default_rng(3).uniform(-1, 1, (5, 6)):
        assert set(dark) == set(obs) and dark in blind.observation_space
        for key in ("rgb", "depth"):
            if key in obs:
                assert dark[key].dtype == obs[key].dtype and not dark[key].any()
        for key in ("joints", "stage", "route"):
            np.testing.assert_array_equal(dark[key], obs[key])
        obs, reward, *_ = seeing.step(action)
        dark, dark_reward, *_ = blind.step(action)
        assert dark_reward == reward
    with pytest.raises(ValueError, match=r"blank_cameras .* obs_mode 'state'"):
        make(blank_cameras=True)


@pytest.mark.parametrize("action_mode", ["joint", "tcp_leg"])
def test_critic_state_is_the_state_observation(action_mode):
    """``critic_state=True`` adds to the rgbd Dict the state env's observation along the same
    seeded trajectory (what the asymmetric critic reads), and only in rgbd mode."""
    kwargs = {"action_mode": action_mode, "phase_goals": True}
    state_env = make(**kwargs)
    image_env = make(
        obs_mode="rgbd",
        renderer="raycast",
        camera_width=8,
        camera_height=8,
        critic_state=True,
        **kwargs,
    )
    check_env(image_env.unwrapped, skip_render_check=True)
    assert image_env.observation_space[CRITIC_STATE_KEY].shape == (STATE_DIM,)
    obs, _ = state_env.reset(seed=7)
    image_obs, _ = image_env.reset(seed=7)
    actions = np.random.default_rng(1).uniform(-1, 1, (6, 6))
    for action in actions:
        np.testing.assert_array_equal(image_obs[CRITIC_STATE_KEY], obs)
        assert image_env.observation_space.contains(image_obs)
        obs, *_ = state_env.step(action)
        image_obs, *_ = image_env.step(action)
    np.testing.assert_array_equal(image_obs[CRITIC_STATE_KEY], obs)
    plain, _ = make(obs_mode="rgbd", renderer="raycast", camera_width=8, camera_height=8).reset()
    assert CRITIC_STATE_KEY not in plain
    with pytest.raises(ValueError, match="critic_state"):
        make(critic_state=True)


def test_zero_action_holds_the_arm():
    env = make()
    env.reset(seed=2)
    q0 = env.unwrapped.sim.qpos_arm()
    for _ in range(50):
        env.step(np.zeros(6))
    assert np.abs(env.unwrapped.sim.qpos_arm() - q0).max() < 0.01


def test_action_moves_each_joint_by_its_step():
    env = make()
    env.reset(seed=2)
    u = env.unwrapped
    q0 = u.sim.qpos_arm()
    a = np.array([1.0, 0.0, -0.5, 0.0, 0.0, 0.0])
    for _ in range(4):
        env.step(a)
    for _ in range(10):
        env.step(np.zeros(6))
    np.testing.assert_allclose(u.sim.qpos_arm() - q0, 4 * a * u.max_joint_step, atol=0.01)


def test_driving_into_the_table_collides_and_terminates():
    env = make(n_obstacles=0)
    env.reset(seed=1)
    # shoulder lift towards the table (joint 1 positive lowers the arm on this branch)
    for _ in range(200):
        _, r, term, _, info = env.step(np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0]))
        if term:
            break
    assert term and info["collision"] and not info["is_success"]
    assert info["collision_pairs"]
    assert info["reward_terms"]["terminal"] == -env.unwrapped.reward_config.collision_penalty


def test_unstable_physics_is_flagged_not_raised(monkeypatch):
    env = make()
    env.reset(seed=0)
    sim = env.unwrapped.sim
    real = sim.step
    monkeypatch.setattr(sim, "step", lambda *a, **k: (real(*a, **k), StepInfo(True, "test"))[1])
    obs, _, term, _, info = env.step(np.zeros(6))
    assert term and info["physics_unstable"] and "test" in info["failure"]
    assert np.isfinite(obs).all()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_obstacles": 11}, "n_obstacles must be an integer in 0..10"),
        ({"n_obstacles": -1}, "n_obstacles"),
        ({"obs_mode": "pixels"}, "obs_mode"),
        ({"renderer": "opengl"}, "renderer"),
        ({"camera_width": 3}, "camera_width"),
        ({"segment": "fly"}, "unknown segment"),
        ({"reward": "sparse"}, "unknown reward 'sparse'"),
        ({"max_joint_step": 0.0}, "max_joint_step"),
    ],
)
def test_bad_arguments_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        make(**kwargs)


def test_bad_actions():
    env = make()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(5))
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.array([0, 0, np.nan, 0, 0, 0]))
    with pytest.raises(RuntimeError, match="reset"):
        make().unwrapped.step(np.zeros(6))


@pytest.mark.parametrize("n", [0, 7, 10])
def test_obstacle_count_reaches_the_sim(n):
    env = make(n_obstacles=n)
    env.reset(seed=3)
    assert env.unwrapped.sim.n_obstacles == n == env.unwrapped.layout.n_obstacles


def test_reward_kinds_share_the_task():
    from cfrs.rewards import RewardConfig

    for kind in ("urs", "ufrs", "cfrs"):
        env = make(reward=kind)
        env.reset(seed=9)
        _, r, _, _, info = env.step(np.zeros(6))
        assert 0.0 < info["reward_terms"]["goodness"] <= 1.5
        # potential shaping (default, gamma 1): holding still earns k (G' - G) = 0 up to the
        # arm's settling in the first step
        assert r == pytest.approx(0.0, abs=2e-3)
        offset = make(reward=kind, reward_config=RewardConfig(kind=kind, shaping="offset"))
        offset.reset(seed=9)
        _, r, _, _, info = offset.step(np.zeros(6))
        if kind == "urs":  # Eq. 2 with the orientation term: -(e_pos + 0.1 m/rad * e_rot)
            assert r == pytest.approx(-(info["e_pos"] + 0.1 * np.radians(info["e_rot"])))
        else:
            assert r == pytest.approx(info["reward_terms"]["goodness"] - 1.0)


def test_sb3_vec_env_and_checker():
    from stable_baselines3.common.env_checker import check_env as sb3_check
    from stable_baselines3.common.vec_env import DummyVecEnv

    sb3_check(make().unwrapped, warn=True)
    venv = DummyVecEnv([lambda: make(), lambda: make()])
    venv.seed(0)
    obs = venv.reset()
    assert obs.shape == (2, STATE_DIM)
    obs, rew, done, info = venv.step(np.zeros((2, 6), np.float32))
    assert rew.shape == (2,) and "e_pos" in info[0]
    venv.close()


def test_async_vector_env_spawn():
    venv = gym.vector.AsyncVectorEnv(
        [lambda: gym.make("cfrs.envs:cfrs/TextileReach-v0") for _ in range(2)], context="spawn"
    )
    obs, info = venv.reset(seed=[0, 1])
    assert obs.shape == (2, STATE_DIM)
    obs, r, term, trunc, info = venv.step(np.zeros((2, 6), np.float32))
    assert r.shape == (2,) and not term.any()
    venv.close()
