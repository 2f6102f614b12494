"""RL fine-tuning of a distilled student (`cfrs.agents.fine_tune`): the student's networks
inside SB3's TD3, a critic warm-up that leaves them alone, and the policy's own first data."""

import dataclasses

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from cfrs.agents import AgentConfig, make_agent
from cfrs.agents.fine_tune import (
    RouteRGBDExtractor,
    anchor_to_student,
    copy_student,
    student_route_features,
)
from cfrs.agents.student import Student
from cfrs.configuration import ConfigError
from cfrs.envs.cell_env import CRITIC_STATE_KEY
from cfrs.saved_runs.train_config import TrainConfig, default_exp_name, learning_aids
from tests.agents.fakes import FakeEnv, rgbd_space


class RouteEnv(FakeEnv):
    """FakeEnv's rgbd space with the route the cell env's phase goals add."""

    def __init__(self, length: int = 15, critic_state: bool = False):
        super().__init__("rgbd", length=length, height=16, width=16)
        parts = dict(rgbd_space(16, 16).spaces)
        parts["route"] = spaces.Box(-5.0, 5.0, (7,), np.float32)
        if critic_state:  # the state an asymmetric critic reads (TextileCellEnv(critic_state))
            parts[CRITIC_STATE_KEY] = spaces.Box(-np.inf, np.inf, (63,), np.float32)
        self.observation_space = spaces.Dict(parts)


def student(route_vector: bool = True, net_arch=(16, 16)) -> Student:
    th.manual_seed(3)
    return Student(RouteEnv().observation_space, 6, 32, net_arch, route_vector=route_vector)


def learner(**changes):
    config = AgentConfig(
        algorithm="td3",
        route_features="vector",
        features_dim=32,
        net_arch=(16, 16),
        buffer_size=400,
        learning_starts=20,
        batch_size=8,
        learning_rate=1e-3,
        noise="gaussian",
        gaussian_sigma=0.1,
        seed=0,
    )
    config = dataclasses.replace(config, **changes)
    return config, make_agent(config, RouteEnv(critic_state=config.asymmetric))


def observations(n: int = 5) -> dict[str, np.ndarray]:
    env = RouteEnv()
    env.reset(seed=1)
    obs = [env._obs() for _ in range(n)]
    return {k: np.stack([o[k] for o in obs]) for k in obs[0]}


def actor_actions(model, obs) -> np.ndarray:
    return model.predict(obs, deterministic=True)[0]


def student_actions(s: Student, obs) -> np.ndarray:
    with th.no_grad():
        return s(s.tensors(obs)).numpy()


def saved_student(path) -> Student:
    """A route-taught student of 16-pixel images written as `cfrs distill` writes one."""
    from cfrs.saved_runs.distill_config import DistillConfig
    from cfrs.saved_runs.students import make_student, save_student
    from cfrs.saved_runs.train_config import config_dict

    distilled = DistillConfig(image_size=16, features_dim=32, net_arch=(16, 16))
    s = make_student(RouteEnv().observation_space, distilled)
    meta = {
        "config": config_dict(distilled),
        "env_id": "cfrs/ClutteredReach-v0",
        "env_kwargs": {"phase_goals": True, "obs_mode": "rgbd"},
        "learning_aids": ["distilled", "teacher_route"],
    }
    save_student(path, s, None, meta)
    return s


def test_the_learner_acts_as_the_student_after_the_copy():
    """Golden property: the actor (and its target) is the student, layer for layer, and
    every critic's image encoder is the student's; the critics' Q heads stay fresh."""
    s = student()
    _, model = learner()
    obs = observations()
    assert not np.allclose(actor_actions(model, obs), student_actions(s, obs), atol=1e-3)
    assert copy_student(model, s) == [
        "actor",
        "actor_target",
        "critic extractor",
        "critic_target extractor",
    ]
    np.testing.assert_allclose(actor_actions(model, obs), student_actions(s, obs), atol=1e-6)
    target = model.actor_target(model.policy.obs_to_tensor(obs)[0]).detach().numpy()
    np.testing.assert_allclose(target, student_actions(s, obs), atol=1e-6)
    encoder = s.extractor.state_dict()
    for part in (model.critic, model.critic_target):
        assert isinstance(part.features_extractor, RouteRGBDExtractor)
        for key, value in part.features_extractor.images.state_dict().items():
            assert th.equal(value, encoder[key]), key


def test_an_asymmetric_learner_takes_the_students_actor_and_keeps_its_state_critic():
    """With a critic on the state (asymmetric) only the actor and its target become the
    student; the critics read the state vector, have no image layer to copy into, and the
    anchored run learns: the critic moves, the anchor does not."""
    from cfrs.agents.asymmetric import StateVectorExtractor

    s = student()
    _, model = learner(asymmetric=True, student_bc_weight=1.0, critic_warmup_steps=10)
    assert copy_student(model, s) == ["actor", "actor_target"]
    anchor_to_student(model)
    obs = {**observations(), CRITIC_STATE_KEY: np.zeros((5, 63), np.float32)}
    np.testing.assert_allclose(actor_actions(model, obs), student_actions(s, obs), atol=1e-6)
    for part in (model.critic, model.critic_target):
        assert isinstance(part.features_extractor, StateVectorExtractor)
    critic = [p.detach().clone() for p in model.critic.parameters()]
    anchor = [p.detach().clone() for p in model.student_actor.parameters()]
    model.learn(60)
    assert any(not th.equal(a, b) for a, b in zip(critic, model.critic.parameters(), strict=True))
    assert all(
        th.equal(a, b) for a, b in zip(anchor, model.student_actor.parameters(), strict=True)
    )


def test_warm_up_trains_the_critics_only_then_the_actor_learns():
    s = student()
    config, model = learner(critic_warmup_steps=1000)
    copy_student(model, s)
    obs = observations()
    before = actor_actions(model, obs)
    critic = [p.detach().clone() for p in model.critic.parameters()]
    model.learn(80)  # 60 gradient steps, all inside the warm-up
    assert model._n_updates == 60
    np.testing.assert_allclose(actor_actions(model, obs), before, atol=1e-6)
    assert any(not th.equal(a, b) for a, b in zip(critic, model.critic.parameters(), strict=True))
    target = model.actor_target(model.policy.obs_to_tensor(obs)[0]).detach().numpy()
    np.testing.assert_allclose(target, before, atol=1e-5)  # Polyak towards an unmoved actor
    # Past the warm-up the actor learns, from fresh Adam moments.
    _, plain = learner(critic_warmup_steps=10)
    copy_student(plain, s)
    plain.learn(80)
    assert not np.allclose(actor_actions(plain, obs), before, atol=1e-4)
    assert plain.actor.optimizer.param_groups[0]["lr"] == pytest.approx(1e-3)


def test_policy_warm_up_actions_are_the_students_not_uniform():
    """warmup_actions = "policy": before learning_starts the buffer holds the policy's
    actions (noise 0 here, so exactly the student's); "random" fills it uniformly."""
    s = student()
    _, model = learner(warmup_actions="policy", gaussian_sigma=0.0, learning_starts=100)
    copy_student(model, s)
    model.learn(30)
    n = model.replay_buffer.pos
    stored = {k: v[:n, 0] for k, v in model.replay_buffer.observations.items()}
    np.testing.assert_allclose(
        model.replay_buffer.actions[:n, 0], student_actions(s, stored), atol=1e-5
    )
    _, uniform = learner(learning_starts=100)
    copy_student(uniform, s)
    uniform.learn(30)
    taken = uniform.replay_buffer.actions[:30, 0]
    kept = {k: v[:30, 0] for k, v in uniform.replay_buffer.observations.items()}
    assert np.abs(taken - student_actions(s, kept)).mean() > 0.2


def test_the_cloning_term_is_the_distance_to_the_frozen_student_on_replay_states():
    """Golden value: with the actor's output layer zeroed (pi = 0) the term is the mean
    squared norm of the student's own actions on the batch's states, computed by the
    Student module; training leaves the anchor untouched."""
    s = student()
    _, model = learner(student_bc_weight=1.0, learning_starts=100)
    copy_student(model, s)
    anchor_to_student(model)
    model.learn(40)  # fills the buffer, no update yet
    with th.no_grad():
        model.actor.mu[-2].weight.zero_()  # the last Linear before the tanh
        model.actor.mu[-2].bias.zero_()
    batch = model.replay_buffer.sample(16)
    pi = model.actor(batch.observations)
    assert float(pi.detach().abs().max()) == 0.0
    loss, kept = model._cloning_loss(batch, pi)
    states = {k: v.numpy() for k, v in batch.observations.items()}
    expected = (student_actions(s, states) ** 2).sum(axis=1).mean()
    assert kept is None and loss.item() == pytest.approx(expected, rel=1e-5)
    frozen = [p.detach().clone() for p in model.student_actor.parameters()]
    model.learn(60, reset_num_timesteps=False)
    assert all(
        th.equal(a, b) for a, b in zip(frozen, model.student_actor.parameters(), strict=True)
    )
    assert not any(p.requires_grad for p in model.student_actor.parameters())


def test_the_cloning_term_holds_the_actor_near_the_student():
    """The same learner with and without the term, past a short warm-up: the cloned actor
    stays several times nearer the student's actions."""
    s = student()
    obs = observations(20)
    drift = {}
    for weight in (0.0, 20.0):
        _, model = learner(critic_warmup_steps=10, student_bc_weight=weight)
        copy_student(model, s)
        if weight > 0:
            anchor_to_student(model)
        model.learn(200)
        drift[weight] = np.abs(actor_actions(model, obs) - student_actions(s, obs)).mean()
    assert drift[20.0] < 0.3 * drift[0.0]


def test_a_student_that_does_not_fit_is_named():
    _, model = learner()
    with pytest.raises(ValueError, match="net_arch: the student's head has layers"):
        copy_student(model, student(net_arch=(16, 8)))
    with pytest.raises(ValueError, match="route_features: the student reads route 'phase'"):
        copy_student(model, student(route_vector=False))
    assert student_route_features(student(route_vector=False)) == "phase"
    _, phase = learner(route_features="phase")
    copy_student(phase, student(route_vector=False))  # fits
    with pytest.raises(ValueError, match="route_features: reads the route beside the images"):
        make_agent(AgentConfig(algorithm="td3", route_features="vector"), FakeEnv())


def test_config_checks_name_what_fine_tuning_needs(tmp_path):
    with pytest.raises(ConfigError, match="critic_warmup_steps, warmup_actions, student_bc_weight"):
        AgentConfig(algorithm="sac", critic_warmup_steps=10)
    with pytest.raises(ConfigError, match="need library sb3 and algorithm td3 or ddpg"):
        AgentConfig(algorithm="sac", student_bc_weight=1.0)
    with pytest.raises(ConfigError, match="student_bc_weight: must be >= 0"):
        TrainConfig(obs_mode="rgbd", algorithm="td3", student_bc_weight=-1.0)
    with pytest.raises(ConfigError, match=r"init_student: .* no such file or folder"):
        TrainConfig(obs_mode="rgbd", algorithm="td3", init_student=str(tmp_path / "nope"))
    with pytest.raises(ConfigError, match="init_student: a student acts on images"):
        TrainConfig(algorithm="td3", init_student=str(tmp_path))
    with pytest.raises(ConfigError, match="need library sb3 and algorithm td3 or ddpg"):
        TrainConfig(obs_mode="rgbd", algorithm="sac", init_student=str(tmp_path))
    with pytest.raises(ConfigError, match="student_bc_weight: need library sb3"):
        TrainConfig(obs_mode="rgbd", algorithm="sac", student_bc_weight=1.0)
    with pytest.raises(ConfigError, match="route_features: reads the route beside the images"):
        TrainConfig(route_features="vector")
    tuned = TrainConfig(obs_mode="rgbd", algorithm="td3", init_student=str(tmp_path))
    assert learning_aids(tuned) == ["ftstudent"]
    anchored = dataclasses.replace(tuned, student_bc_weight=2.5, student_bc_decay_steps=4000)
    assert default_exp_name(anchored).endswith("_sbc2.5d4000_ftstudent")


def test_train_names_the_settings_a_student_needs_before_making_a_run_folder(tmp_path):
    """`cfrs train --init-student` reads the student's record first: a learner whose
    networks would not fit gets one error listing every setting to change, and no run
    folder is made."""
    from cfrs.training.train import check_student

    saved_student(tmp_path / "student.npz")
    config = TrainConfig(
        obs_mode="rgbd",
        algorithm="td3",
        init_student=str(tmp_path / "student.npz"),
        out=str(tmp_path / "runs"),
    )
    with pytest.raises(ConfigError) as error:
        check_student(config)
    assert str(error.value).endswith(
        "needs image_size = 16, features_dim = 32, net_arch = [16, 16], route_features = 'vector'"
    )
    fitting = dataclasses.replace(
        config, image_size=16, features_dim=32, net_arch=(16, 16), route_features="vector"
    )
    check_student(fitting)  # fits: no error
    assert not (tmp_path / "runs").exists()
    from cfrs.training.train import train

    no_student = dataclasses.replace(fitting, init_student=None, student_bc_weight=1.0)
    with pytest.raises(ConfigError, match="student_bc_weight: clones a student: give --init"):
        train(no_student)
    assert not (tmp_path / "runs").exists()


def test_train_anchors_the_learner_to_the_student_file(tmp_path):
    """`start_from_student` (what `cfrs train` runs on a fresh or, with the term, a resumed
    run) loads the student's record and freezes it as the anchor: its actions are the
    student's."""
    from cfrs.training.train import start_from_student

    th.manual_seed(5)
    s = saved_student(tmp_path / "student.npz")
    config = TrainConfig(
        obs_mode="rgbd",
        algorithm="td3",
        init_student=str(tmp_path / "student.npz"),
        image_size=16,
        features_dim=32,
        net_arch=(16, 16),
        route_features="vector",
        student_bc_weight=1.0,
    )
    _, model = learner(student_bc_weight=1.0)
    assert model.student_actor is None
    start_from_student(model, config)
    obs = observations()
    anchor = model.student_actor(model.policy.obs_to_tensor(obs)[0]).detach().numpy()
    np.testing.assert_allclose(anchor, student_actions(s, obs), atol=1e-6)
    np.testing.assert_allclose(actor_actions(model, obs), anchor, atol=1e-6)
