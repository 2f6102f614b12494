"""The SBX (JAX) learners: built like the SB3 ones, and checkpointed in the same safe format.

The first test per algorithm pays for importing JAX and for jit-compiling the update loop
twice (each freshly built model traces its own networks), so it takes several seconds.
"""

import dataclasses
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest
from stable_baselines3.common.buffers import NStepReplayBuffer

from cfrs.agents import (
    AgentConfig,
    CheckpointError,
    ScaledNoise,
    exploration_callback,
    load_replay,
    make_agent,
    read_checkpoint,
    restore_checkpoint,
    save_checkpoint,
    save_replay,
)
from cfrs.agents.jax_checkpoints import model_leaves
from cfrs.envs.cell_env import STATE_DIM
from tests.agents.fakes import FakeEnv

ROOT = Path(__file__).resolve().parents[2]
OBS = np.random.default_rng(0).normal(size=(8, STATE_DIM)).astype(np.float32)


def _config(algorithm: str, **changes) -> AgentConfig:
    base = AgentConfig(
        library="sbx",
        algorithm=algorithm,
        net_arch=(32, 32),
        learning_starts=50,
        batch_size=16,
        buffer_size=300,
        epsilon=0.5,
        epsilon_decay_steps=100,
        seed=0,
    )
    return dataclasses.replace(base, **changes)


def _env() -> FakeEnv:
    return FakeEnv(length=25)


def _actions(model) -> np.ndarray:
    return model.predict(OBS, deterministic=True)[0]


def _learn(model, config: AgentConfig, steps: int, reset: bool = True):
    """`model.learn` with the noise-decay callback, as `cfrs.training.train` runs it."""
    callback = exploration_callback(config)
    model.learn(steps, callback=callback, reset_num_timesteps=reset)
    return callback


def _reseed_like_a_resume(model, seed: int) -> None:
    """Give a live model what a resumed run gets outside its checkpoint: numpy, torch, the
    action space and the env seeded from `seed`, a new episode, and the JAX keys kept."""
    keys = model.key, model.policy.key, model.policy.noise_key
    model.set_random_seed(seed)
    model.key, model.policy.key, model.policy.noise_key = keys
    model._last_obs = None


def _assert_same_leaves(a, b) -> None:
    la, lb = model_leaves(a), model_leaves(b)
    assert la.keys() == lb.keys()
    for name in la:
        assert [p for p, _ in la[name]] == [p for p, _ in lb[name]]
        for (path, x), (_, y) in zip(la[name], lb[name], strict=True):
            np.testing.assert_array_equal(x, y, err_msg=f"{name}{path}")


@pytest.mark.parametrize("algorithm", ["sac", "td3", "crossq"])
def test_restored_copy_acts_and_trains_exactly_like_the_original(tmp_path, algorithm):
    """Actions, counters and every leaf survive the file; then the restored copy and the
    original, reseeded alike, stay bit-identical through 40 more steps. That needs the
    stored JAX keys: with the key make_agent drew instead, TD3's target noise and SAC's
    action samples differ and the weights part after the first update."""
    config = _config(algorithm)
    model = make_agent(config, _env())
    _learn(model, config, 150)
    ckpt, replay = tmp_path / "step.npz", tmp_path / "replay.npz"
    save_checkpoint(model, ckpt, {"note": "hello"})
    save_replay(model.replay_buffer, replay)

    resumed_config = dataclasses.replace(config, seed=123)  # train.py reseeds a resume
    restored = make_agent(resumed_config, _env())
    checkpoint = read_checkpoint(ckpt)
    assert checkpoint.state["library"] == "sbx" and checkpoint.meta == {"note": "hello"}
    restore_checkpoint(restored, checkpoint)
    load_replay(restored.replay_buffer, replay)
    np.testing.assert_allclose(_actions(restored), _actions(model), rtol=0, atol=1e-6)
    assert restored.num_timesteps == model.num_timesteps == 150
    assert restored._n_updates == model._n_updates == 100
    assert restored._episode_num == model._episode_num == 6
    _assert_same_leaves(restored, model)
    pos = model.replay_buffer.pos
    np.testing.assert_array_equal(
        restored.replay_buffer.observations[:pos], model.replay_buffer.observations[:pos]
    )

    # straight on, before anything else draws from numpy's global generator
    callback = _learn(restored, resumed_config, 40, reset=False)
    _reseed_like_a_resume(model, 123)
    _learn(model, resumed_config, 40, reset=False)
    assert restored.num_timesteps == model.num_timesteps == 190
    _assert_same_leaves(restored, model)
    np.testing.assert_array_equal(_actions(restored), _actions(model))
    if algorithm == "td3":  # the noise schedule drives the sbx model's numpy noise
        assert isinstance(restored.action_noise, ScaledNoise)
        assert callback.scale == pytest.approx(0.5 ** (190 / 100))
        assert restored.action_noise.scale == model.action_noise.scale == callback.scale


def test_hyperparameters_reach_sbx():
    import sbx

    ddpg = make_agent(_config("ddpg", learning_rate=0.003, n_steps=3), _env())
    assert isinstance(ddpg, sbx.DDPG)
    assert ddpg.lr_schedule(1) == ddpg.qf_learning_rate == 0.003  # sbx's own default is 1e-3
    assert (ddpg.gamma, ddpg.tau, ddpg.batch_size, ddpg.buffer_size) == (0.99, 0.005, 16, 300)
    assert (ddpg.learning_starts, ddpg.seed) == (50, 0)
    assert ddpg.train_freq.frequency == 1 and ddpg.gradient_steps == -1
    assert ddpg.policy.n_critics == 1 and ddpg.policy.net_arch_pi == [32, 32]
    assert isinstance(ddpg.action_noise, ScaledNoise)
    assert isinstance(ddpg.replay_buffer, NStepReplayBuffer)  # sbx builds SB3's n-step buffer
    assert ddpg.replay_buffer.n_steps == 3
    sac = make_agent(_config("sac", learning_rate=0.001), _env())
    assert isinstance(sac, sbx.SAC) and sac.action_noise is None
    assert sac.policy.actor_state.opt_state.hyperparams["learning_rate"] == np.float32(0.001)
    assert sac.policy.n_critics == 2


def test_crossq_is_sbx_crossq_on_the_configs_networks_with_batch_renormalised_critics():
    """CrossQ: no action noise and no epsilon schedule (it explores by its own policy), no
    target networks (no tau, no target parameters among the checkpoint's leaves), the
    config's net_arch for actor and critics, and the critics' batch statistics checkpointed
    (a restore without them would normalise by the wrong moments)."""
    import sbx

    config = _config("crossq", learning_rate=0.002)
    model = make_agent(config, _env())
    assert isinstance(model, sbx.CrossQ) and model.action_noise is None
    assert exploration_callback(config) is None
    assert model.lr_schedule(1) == model.qf_learning_rate == 0.002
    assert model.policy.net_arch_pi == model.policy.net_arch_qf == [32, 32]
    leaves = model_leaves(model)
    paths = [p for p, _ in leaves["qf_state"]]
    assert any("batch_stats" in p for p in paths)
    assert not any("target" in p for name in leaves for p, _ in leaves[name])
    _learn(model, config, 120)
    stats = [x for p, x in model_leaves(model)["qf_state"] if "batch_stats" in p and "mean" in p]
    assert stats and any(np.abs(x).max() > 0 for x in stats)  # the moments have moved
    with pytest.raises(ValueError, match="algorithm: crossq is SBX's"):
        AgentConfig(library="sb3", algorithm="crossq")
    with pytest.raises(ValueError, match="demonstrations need algorithm ddpg or td3, not crossq"):
        AgentConfig(library="sbx", algorithm="crossq", demo_episodes=2)


def test_fewer_gradient_steps_than_env_steps_count_as_configured():
    """train_freq 4, gradient_steps 2: after learning_starts (50), a round of 2 updates
    every 4 env steps. SB3 collects whole rounds, so learn(150) stops at 152: rounds end at
    52, 56, ..., 152 (26 of them), 52 updates, against 100 at the default ratio of one."""
    config = _config("td3", train_freq=4, gradient_steps=2)
    model = make_agent(config, _env())
    assert model.train_freq.frequency == 4 and model.gradient_steps == 2
    _learn(model, config, 150)
    assert (model.num_timesteps, model._n_updates) == (152, 52)
    plain = make_agent(_config("td3"), _env())
    _learn(plain, _config("td3"), 150)
    assert (plain.num_timesteps, plain._n_updates) == (150, 100)


def test_mismatched_or_damaged_checkpoints_are_refused(tmp_path):
    path = tmp_path / "small.npz"
    save_checkpoint(make_agent(_config("td3"), _env()), path)
    wider = make_agent(_config("td3", net_arch=(64, 64)), _env())
    with pytest.raises(CheckpointError, match=r"small\.npz.*net_arch.*float32\[63, 32\]"):
        restore_checkpoint(wider, read_checkpoint(path))
    deeper = make_agent(_config("td3", net_arch=(32, 32, 32)), _env())
    with pytest.raises(CheckpointError, match="leaves, the model has"):
        restore_checkpoint(deeper, read_checkpoint(path))
    with pytest.raises(CheckpointError, match="holds a TD3 model, not a SAC"):
        restore_checkpoint(make_agent(_config("sac"), _env()), read_checkpoint(path))

    checkpoint = read_checkpoint(path)
    del checkpoint.arrays["t3"]
    with pytest.raises(CheckpointError, match="damaged tree record"):
        restore_checkpoint(make_agent(_config("td3"), _env()), checkpoint)
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(path.read_bytes()[:500])
    with pytest.raises(CheckpointError, match=r"truncated\.npz: not a readable checkpoint"):
        read_checkpoint(truncated)


def test_checkpoints_of_the_other_library_are_refused(tmp_path):
    sb3_path, sbx_path = tmp_path / "sb3.npz", tmp_path / "sbx.npz"
    sb3_config = _config("td3", library="sb3")
    save_checkpoint(make_agent(sb3_config, _env()), sb3_path)
    save_checkpoint(make_agent(_config("td3"), _env()), sbx_path)
    assert read_checkpoint(sb3_path).library == "sb3"
    with pytest.raises(CheckpointError, match=r"sb3\.npz: holds a sb3 TD3 .* into a sbx model"):
        restore_checkpoint(make_agent(_config("td3"), _env()), read_checkpoint(sb3_path))
    with pytest.raises(CheckpointError, match=r"holds a sbx TD3 .* library='sbx'"):
        restore_checkpoint(make_agent(sb3_config, _env()), read_checkpoint(sbx_path))


def test_layer_norm_builds_normalised_critics_and_round_trips(tmp_path):
    """layer_norm adds a scale and a bias per hidden layer to each critic (not the actor);
    its checkpoints restore only into a model built the same way."""
    plain = make_agent(_config("td3"), _env())
    normed = make_agent(_config("td3", layer_norm=True), _env())
    assert normed.policy.layer_norm and not plain.policy.layer_norm
    count = {name: len(leaves) for name, leaves in model_leaves(normed).items()}
    base = {name: len(leaves) for name, leaves in model_leaves(plain).items()}
    assert count.keys() == base.keys()
    grown = {name: count[name] - base[name] for name in count if count[name] != base[name]}
    # (scale, bias) x 2 hidden layers, in the params, the target params and Adam's two
    # moments; each leaf stacks the 2 critics
    assert grown == {"qf_state": 2 * 2 * 4}, grown
    ln = [x for p, x in model_leaves(normed)["qf_state"] if "LayerNorm" in str(p)]
    assert {x.shape for x in ln} == {(2, 32)}
    path = tmp_path / "ln.npz"
    save_checkpoint(normed, path)
    again = make_agent(_config("td3", layer_norm=True), _env())
    restore_checkpoint(again, read_checkpoint(path))
    np.testing.assert_array_equal(_actions(again), _actions(normed))
    with pytest.raises(CheckpointError, match="leaves, the model has"):
        restore_checkpoint(plain, read_checkpoint(path))


def test_config_validation():
    with pytest.raises(ValueError, match="library: must be one of"):
        AgentConfig(library="jax")
    with pytest.raises(ValueError, match="layer_norm: critic LayerNorm needs library sbx"):
        AgentConfig(library="sb3", algorithm="td3", layer_norm=True)
    with pytest.raises(ValueError, match="demo_episodes: demonstrations need library sb3"):
        AgentConfig(library="sbx", algorithm="td3", demo_episodes=2)
    with pytest.raises(ValueError, match="library: sbx takes state observations only"):
        make_agent(_config("sac"), FakeEnv("rgbd", height=8, width=8))


def test_the_sb3_path_never_imports_jax(tmp_path):
    code = (
        "import sys\n"
        "from cfrs.agents import AgentConfig, make_agent, save_checkpoint, read_checkpoint,"
        " restore_checkpoint\n"
        "from tests.agents.fakes import FakeEnv\n"
        "model = make_agent(AgentConfig(buffer_size=10, net_arch=(8,)), FakeEnv())\n"
        "save_checkpoint(model, sys.argv[1])\n"
        "restore_checkpoint(model, read_checkpoint(sys.argv[1]))\n"
        "loaded = sorted(m for m in sys.modules if m.split('.')[0] in ('jax', 'sbx', 'flax'))\n"
        "assert not loaded, loaded\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path / "ckpt.npz")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-2000:]


def test_actor_squash_penalty_reads_the_actors_pre_activation_and_shrinks_it():
    """pre_tanh is the actor's own u (tanh u = the action); the penalised loss is the plain
    one plus w mean(u^2), and training with a large w keeps |u| far below the plain run's."""
    import jax
    import jax.numpy as jnp

    from cfrs.agents.squash_penalty import pre_tanh, squash_penalty_class

    model = make_agent(_config("td3", actor_squash_penalty=0.5), _env())
    assert type(model).__name__ == "TD3SquashPenalty" and model.squash_penalty == 0.5
    assert squash_penalty_class(type(model).__mro__[1], 0.5) is type(model)  # one per weight
    actor = model.policy.actor_state
    u = pre_tanh(actor.params, jnp.asarray(OBS))
    np.testing.assert_allclose(np.tanh(u), actor.apply_fn(actor.params, OBS), atol=1e-6)
    # the loss SBX would compute, plus the penalty
    state, qf, key = model.policy.actor_state, model.policy.qf_state, jax.random.PRNGKey(1)
    _, _, loss, _ = type(model).update_actor(state, qf, jnp.asarray(OBS), key)
    _, dropout = jax.random.split(key)
    q = qf.apply_fn(qf.params, OBS, np.tanh(u), rngs={"dropout": dropout})
    plain = -np.min(np.asarray(q), axis=0).mean()
    assert float(loss) == pytest.approx(plain + 0.5 * float(np.mean(np.asarray(u) ** 2)), 1e-5)

    def trained_u(weight):
        config = _config("td3", actor_squash_penalty=weight, learning_rate=3e-3)
        m = make_agent(config, _env())
        _learn(m, config, 400)
        return float(np.abs(pre_tanh(m.policy.actor_state.params, jnp.asarray(OBS))).mean())

    assert trained_u(0.5) < 0.5 * trained_u(0.0)
    with pytest.raises(ValueError, match="actor_squash_penalty: needs library sbx"):
        AgentConfig(library="sb3", algorithm="td3", actor_squash_penalty=0.1)
    with pytest.raises(ValueError, match="actor_squash_penalty: needs library sbx"):
        AgentConfig(library="sbx", algorithm="sac", actor_squash_penalty=0.1)
    with pytest.raises(ValueError, match="actor_squash_penalty: must be >= 0"):
        AgentConfig(library="sbx", algorithm="td3", actor_squash_penalty=-1.0)


def test_an_actor_with_hidden_fields_ignores_them_the_critic_does_not(tmp_path):
    """actor_hidden_fields: changing only the hidden fields leaves every action unchanged
    (and changing a kept one does not); the actor's first layer is narrower by their width;
    it trains, and a checkpoint round trip gives the same actions."""
    from cfrs.envs.cell_env import state_layout

    hidden = ("phase", "route_phase")
    config = _config("td3", actor_hidden_fields=hidden, learning_rate=3e-3)
    model = make_agent(config, _env())
    layout = state_layout()
    kernel = model.policy.actor_state.params["params"]["Dense_0"]["kernel"]
    assert kernel.shape[0] == STATE_DIM - 6
    _learn(model, config, 200)
    before = _actions(model)
    shuffled = OBS.copy()
    for name in hidden:
        shuffled[:, layout[name]] = np.random.default_rng(1).normal(size=(8, 3))
    assert np.array_equal(model.predict(shuffled, deterministic=True)[0], before)
    kept = OBS.copy()
    kept[:, layout["leg_delta"]] += 1.0
    assert not np.allclose(model.predict(kept, deterministic=True)[0], before)
    q = model.policy.qf_state
    q_of = lambda o: np.asarray(q.apply_fn(q.params, o, before, rngs={"dropout": model.key}))  # noqa: E731
    assert not np.allclose(q_of(OBS), q_of(shuffled))  # the critic reads the phase
    path = tmp_path / "masked.npz"
    save_checkpoint(model, path)
    fresh = make_agent(config, _env())
    restore_checkpoint(fresh, read_checkpoint(path))
    np.testing.assert_array_equal(_actions(fresh), before)
    with pytest.raises(ValueError, match="actor_hidden_fields: \\['phse'\\] are not state"):
        make_agent(_config("td3", actor_hidden_fields=("phse",)), _env())
    with pytest.raises(ValueError, match="actor_hidden_fields: needs library sbx"):
        AgentConfig(library="sbx", algorithm="sac", actor_hidden_fields=hidden)


def test_stage_heads_act_by_the_stage_one_hot_and_train_only_that_head(tmp_path):
    """actor_stage_heads: the same state in another stage gets another head's action; training
    on reach states only changes the reach head and leaves the other two bit-identical; a
    checkpoint round trip gives the same actions."""
    from cfrs.envs.cell_env import state_layout

    stage = state_layout()["stage"]

    class ReachOnly(FakeEnv):
        def _obs(self):
            obs = super()._obs()
            obs[stage] = (1.0, 0.0, 0.0)
            return obs

    config = _config("td3", actor_stage_heads=True, actor_hidden_fields=("stage",))
    model = make_agent(config, ReachOnly(length=25))
    kernel = model.policy.actor_state.params["params"]["Dense_0"]["kernel"]
    assert kernel.shape == (3, STATE_DIM - 3, 32)  # three heads, the stage not an input
    obs = np.repeat(OBS[:1], 3, axis=0)
    obs[:, stage] = np.eye(3)
    first = model.predict(obs, deterministic=True)[0]
    assert not np.allclose(first[0], first[1]) and not np.allclose(first[1], first[2])
    initial = jax.tree_util.tree_map(np.asarray, model.policy.actor_state.params)
    _learn(model, config, 200)
    trained = model.policy.actor_state.params
    for path, leaf in jax.tree_util.tree_leaves_with_path(trained):
        np.testing.assert_array_equal(np.asarray(leaf[1:]), _leaf(initial, path)[1:], str(path))
    after = model.predict(obs, deterministic=True)[0]
    assert not np.allclose(after[0], first[0])
    np.testing.assert_array_equal(after[1:], first[1:])
    path = tmp_path / "heads.npz"
    save_checkpoint(model, path)
    fresh = make_agent(config, ReachOnly())
    restore_checkpoint(fresh, read_checkpoint(path))
    np.testing.assert_array_equal(fresh.predict(obs, deterministic=True)[0], after)
    with pytest.raises(ValueError, match="actor_stage_heads: needs library sbx"):
        AgentConfig(library="sb3", algorithm="td3", actor_stage_heads=True)


def _leaf(tree, path):
    for key in path:
        tree = tree[key.key]
    return tree


@pytest.mark.parametrize("n_steps", [1, 3])
def test_temporal_smoothness_buffer_hands_each_state_its_successor(n_steps):
    """The buffer's samples are [s | s'] with s' one env step after s (also with n-step
    targets, whose next observation is n steps on), and everything else is the base
    buffer's sample of the same draw, env by env."""
    from stable_baselines3.common.buffers import ReplayBuffer

    from cfrs.agents.smoothness import one_step_next_buffer

    env = _env()
    base = NStepReplayBuffer if n_steps > 1 else ReplayBuffer
    kwargs = {"n_steps": n_steps, "gamma": 0.9} if n_steps > 1 else {}
    space, actions = env.observation_space, env.action_space
    plain = base(64, space, actions, n_envs=2, **kwargs)
    paired = one_step_next_buffer(base)(64, space, actions, n_envs=2, **kwargs)
    dim = space.shape[0]
    for t in range(40):  # env k's state at step t is t + 100 k in every coordinate
        obs = np.stack([np.full(dim, t + 100.0 * k) for k in range(2)]).astype(np.float32)
        done = np.array([t % 9 == 8, t % 13 == 12])
        for buffer in (plain, paired):
            buffer.add(obs, obs + 1, np.zeros((2, 6)), np.ones(2), done, [{}, {}])
    np.random.seed(5)  # noqa: NPY002 (SB3's buffers sample from numpy's global generator)
    a = plain.sample(32)
    np.random.seed(5)  # noqa: NPY002
    b = paired.sample(32)
    s, s_next = b.observations[:, :dim].numpy(), b.observations[:, dim:].numpy()
    np.testing.assert_array_equal(s, a.observations.numpy())
    np.testing.assert_array_equal(s_next, s + 1)  # the stored one-step successor, same env
    for field in ("actions", "next_observations", "dones", "rewards"):
        np.testing.assert_array_equal(getattr(a, field).numpy(), getattr(b, field).numpy())
    if n_steps > 1:  # the critic's next state is further on than the actor's successor
        assert (a.next_observations.numpy()[:, 0] > s_next[:, 0]).any()


def test_temporal_smoothness_adds_caps_term_and_steadies_the_actor():
    """The actor loss is SBX's plus w mean |pi(s) - pi(s')|^2 on [s | s'] batches; the critic
    update reads s alone; a large w trains an actor whose consecutive actions differ far less
    than the plain run's."""
    import jax
    import jax.numpy as jnp

    from cfrs.agents.smoothness import temporal_smoothness_class

    config = _config("td3", actor_temporal_smoothness=0.5, n_steps=3)
    model = make_agent(config, _env())
    assert type(model).__name__ == "TD3TemporalSmoothness" and model.temporal_smoothness == 0.5
    assert type(model.replay_buffer).__name__ == "OneStepNextNStepReplayBuffer"
    assert model.replay_buffer.n_steps == 3
    assert temporal_smoothness_class(type(model).__mro__[1], 0.5, STATE_DIM) is type(model)
    after = np.random.default_rng(1).normal(size=OBS.shape).astype(np.float32)
    both = jnp.asarray(np.concatenate([OBS, after], axis=1))
    actor, qf, key = model.policy.actor_state, model.policy.qf_state, jax.random.PRNGKey(1)
    _, _, loss, _ = type(model).update_actor(actor, qf, both, key)
    _, dropout = jax.random.split(key)
    a_now, a_after = actor.apply_fn(actor.params, OBS), actor.apply_fn(actor.params, after)
    q = qf.apply_fn(qf.params, OBS, a_now, rngs={"dropout": dropout})
    plain = -np.min(np.asarray(q), axis=0).mean()
    change = float(np.mean(np.sum((np.asarray(a_now) - np.asarray(a_after)) ** 2, axis=-1)))
    assert float(loss) == pytest.approx(plain + 0.5 * change, 1e-5)

    def trained_change(weight):
        changes = {"actor_temporal_smoothness": weight, "learning_rate": 3e-3}
        config = _config("td3", **changes)
        m = make_agent(config, _env())
        _learn(m, config, 400)
        state = m.policy.actor_state
        moved = state.apply_fn(state.params, OBS) - state.apply_fn(state.params, after)
        return float(np.mean(np.sum(np.asarray(moved) ** 2, axis=-1)))

    assert trained_change(5.0) < 0.5 * trained_change(0.0)
    with pytest.raises(ValueError, match="actor_temporal_smoothness: needs library sbx"):
        AgentConfig(library="sb3", algorithm="td3", actor_temporal_smoothness=0.1)
    with pytest.raises(ValueError, match="actor_temporal_smoothness and actor_squash_penalty"):
        AgentConfig(
            library="sbx", algorithm="td3", actor_temporal_smoothness=0.1, actor_squash_penalty=1
        )
