"""The distilled student: what it reads, its route inputs, its outputs."""

from collections.abc import Mapping

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from cfrs.agents.student import (
    LOCALIZED_ESTIMATE,
    ROUTE_INPUTS,
    STUDENT_KEYS,
    Student,
    route_inputs,
)
from tests.agents.fakes import rgbd_space


def _space(rgb: bool = True) -> spaces.Dict:
    space = rgbd_space(16, 16, rgb=rgb)
    return spaces.Dict({**space.spaces, "route": spaces.Box(-np.inf, np.inf, (7,), np.float32)})


def _obs(space: spaces.Dict, seed: int = 0) -> dict[str, np.ndarray]:
    space.seed(seed)
    obs = space.sample()
    obs["route"] = np.array([0, 1, 0, 0.25, 0.1, -0.2, 0.05], np.float32)
    return obs


class Recording(Mapping):
    """An observation that records which keys are read."""

    def __init__(self, data):
        self.data, self.read = data, set()

    def __getitem__(self, key):
        self.read.add(key)
        return self.data[key]

    def __iter__(self):
        return iter(self.data)

    def __len__(self):
        return len(self.data)


def test_student_reads_only_its_keys():
    th.manual_seed(0)
    space = _space()
    student = Student(space, features_dim=16, net_arch=(8,))
    assert student.keys == STUDENT_KEYS
    obs = _obs(space)
    poisoned = Recording({**obs, "state": np.full(63, np.nan, np.float32)})
    action, _ = student.predict(poisoned)
    assert poisoned.read == set(STUDENT_KEYS)  # never the privileged state
    assert np.isfinite(action).all()
    clean, _ = student.predict(obs)
    np.testing.assert_array_equal(action, clean)


def test_without_rgb_the_student_reads_depth_only():
    student = Student(_space(rgb=False), features_dim=16, net_arch=(8,))
    assert student.keys == ("depth", "joints", "stage", "route")
    assert student.extractor.in_channels == 1


def test_route_inputs_by_hand():
    # (30 mm, 40 mm, 0): 50 mm long; / 10 cm, / (5 + 5) cm, / (5 + 1) cm.
    route = th.tensor([[0.0, 0.0, 1.0, 0.5, 0.03, 0.04, 0.0]])
    got = route_inputs(route)[0].tolist()
    want = [0, 0, 1, 0.5, 0.3, 0.4, 0, 0.3, 0.4, 0, 0.5, 0.4 / 0.6, 0]
    assert len(got) == ROUTE_INPUTS
    assert got == pytest.approx(want, abs=1e-6)


def test_batched_forward_equals_single_predictions_and_is_bounded():
    th.manual_seed(1)
    space = _space()
    student = Student(space, features_dim=16, net_arch=(8, 8)).eval()
    batch = [_obs(space, seed) for seed in range(3)]
    stacked = {k: np.stack([o[k] for o in batch]) for k in student.keys}
    with th.no_grad():
        out = student(student.tensors(stacked)).numpy()
    assert out.shape == (3, 6) and np.abs(out).max() <= 1.0
    for row, obs in zip(out, batch, strict=True):
        np.testing.assert_allclose(student.predict(obs)[0], row, atol=1e-6)


def test_refuses_a_state_space():
    with pytest.raises(ValueError, match="rgbd Dict"):
        Student(spaces.Box(-1, 1, (63,), np.float32))


def test_without_the_route_vector_the_student_reads_only_its_phase():
    """route_vector=False: the vector to the goal (route[4:7]) no longer moves the action,
    the latched phase and the fraction done still do; with it, the vector does."""
    space = _space()
    obs = _obs(space)
    moved = {**obs, "route": obs["route"] + np.array([0, 0, 0, 0, 0.3, 0.2, -0.4], np.float32)}
    other_phase = {**obs, "route": np.array([0, 0, 1, 0.75, 0.1, -0.2, 0.05], np.float32)}
    th.manual_seed(0)
    blind = Student(space, features_dim=16, net_arch=(8,), route_vector=False)
    th.manual_seed(0)
    seeing = Student(space, features_dim=16, net_arch=(8,))
    assert blind.head[0].in_features == 16 + 4 and seeing.head[0].in_features == 16 + ROUTE_INPUTS
    np.testing.assert_array_equal(blind.predict(obs)[0], blind.predict(moved)[0])
    assert np.abs(blind.predict(obs)[0] - blind.predict(other_phase)[0]).max() > 1e-4
    assert np.abs(seeing.predict(obs)[0] - seeing.predict(moved)[0]).max() > 1e-4


def test_the_action_reads_the_obstacle_heads_estimate_when_asked():
    """obstacle_to_action: the head's first four outputs (d_min, nearest_dir) are action
    inputs, detached: moving them moves the action, and the action's gradient never
    reaches the obstacle head."""
    space = _space()
    obs = _obs(space)
    th.manual_seed(0)
    student = Student(
        space, features_dim=16, net_arch=(8,), obstacle_dim=31, obstacle_to_action=True
    )
    assert student.head[0].in_features == 16 + LOCALIZED_ESTIMATE + ROUTE_INPUTS
    before = student.predict(obs)[0]
    with th.no_grad():
        student.obstacle_head[-1].bias[:LOCALIZED_ESTIMATE] += 5.0
    assert np.abs(student.predict(obs)[0] - before).max() > 1e-4
    with th.no_grad():
        student.obstacle_head[-1].bias[:LOCALIZED_ESTIMATE] -= 5.0
        student.obstacle_head[-1].bias[LOCALIZED_ESTIMATE:] += 5.0  # the boxes' rows: unread
    np.testing.assert_allclose(student.predict(obs)[0], before, atol=1e-6)
    actions, _ = student.act_and_predict(student.tensors(obs, batched=False))
    actions.sum().backward()
    assert all(p.grad is None for p in student.obstacle_head.parameters())
    with pytest.raises(ValueError, match="obstacle_to_action reads 4 outputs"):
        Student(space, features_dim=16, net_arch=(8,), obstacle_to_action=True)
