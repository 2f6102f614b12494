import json
import os
import pickle
import zipfile

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.buffers import DictReplayBuffer, ReplayBuffer

from cfrs.agents import (
    AgentConfig,
    CheckpointError,
    load_replay,
    make_agent,
    read_checkpoint,
    restore_checkpoint,
    save_checkpoint,
    save_replay,
)
from cfrs.envs.cell_env import STATE_DIM
from tests.agents.fakes import FakeEnv, rgbd_space


def _trained(algorithm: str, seed: int):
    config = AgentConfig(
        algorithm=algorithm,
        buffer_size=200,
        learning_starts=16,
        batch_size=8,
        seed=seed,
        net_arch=(16, 16),
    )
    model = make_agent(config, FakeEnv(length=10))
    model.learn(40)
    return config, model


def _assert_same_state(a, b):
    sa, sb = a.policy.state_dict(), b.policy.state_dict()
    assert sa.keys() == sb.keys()
    for key in sa:
        assert th.equal(sa[key], sb[key]), key
    oa, ob = a.policy.actor.optimizer.state_dict(), b.policy.actor.optimizer.state_dict()
    for i, state in oa["state"].items():
        for key, value in state.items():
            assert th.equal(value, ob["state"][i][key]), (i, key)
    assert oa["param_groups"][0]["betas"] == tuple(ob["param_groups"][0]["betas"])


@pytest.mark.parametrize("algorithm", ["ddpg", "sac"])
def test_round_trip_restores_weights_optimizers_counters(tmp_path, algorithm):
    config, model = _trained(algorithm, seed=0)
    path = tmp_path / "ckpt.npz"
    save_checkpoint(model, path, {"note": "hello"})
    fresh = make_agent(
        AgentConfig(**{**config.__dict__, "seed": 99}), FakeEnv(length=10), buffer_size=1
    )
    restore_checkpoint(fresh, read_checkpoint(path))
    _assert_same_state(model, fresh)
    assert fresh.num_timesteps == model.num_timesteps == 40
    assert fresh._n_updates == model._n_updates > 0
    assert fresh._episode_num == model._episode_num == 4
    if algorithm == "sac":
        assert th.equal(fresh.log_ent_coef, model.log_ent_coef)
        assert fresh.ent_coef_optimizer.param_groups[0]["params"][0] is fresh.log_ent_coef
    obs = np.random.default_rng(0).normal(size=(5, STATE_DIM)).astype(np.float32)
    np.testing.assert_array_equal(
        model.predict(obs, deterministic=True)[0], fresh.predict(obs, deterministic=True)[0]
    )
    assert read_checkpoint(path).meta == {"note": "hello"}


def test_checkpoint_holds_only_plain_npy_arrays(tmp_path):
    _, model = _trained("ddpg", seed=1)
    path = tmp_path / "ckpt.npz"
    save_checkpoint(model, path)
    with zipfile.ZipFile(path) as archive:
        for name in archive.namelist():
            assert name.endswith(".npy")
            head = archive.read(name)[:128]
            assert head.startswith(b"\x93NUMPY")  # an .npy header, not a pickle (b"\x80")
            assert b"'descr': '|O'" not in head and b"'descr': 'O'" not in head
    with np.load(path, allow_pickle=False) as data:  # raises on any object array
        assert all(data[k].dtype != object for k in data.files)


def test_loading_never_unpickles(tmp_path, monkeypatch):
    config, model = _trained("td3", seed=2)
    path = tmp_path / "ckpt.npz"
    save_checkpoint(model, path)

    def refuse(*args, **kwargs):
        raise AssertionError("unpickling attempted")

    monkeypatch.setattr(pickle, "load", refuse)
    monkeypatch.setattr(pickle, "loads", refuse)
    monkeypatch.setattr(pickle, "Unpickler", refuse)
    monkeypatch.setattr(th, "load", refuse)
    fresh = make_agent(config, FakeEnv(length=10), buffer_size=1)
    restore_checkpoint(fresh, read_checkpoint(path))
    _assert_same_state(model, fresh)


class _Payload:
    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_a_file_with_a_pickle_is_refused_not_run(tmp_path):
    marker = tmp_path / "pwned"
    payload = _Payload()
    payload.marker = marker
    path = tmp_path / "evil.npz"
    np.savez(path, __state__=np.array([payload], dtype=object))
    with pytest.raises(CheckpointError):
        read_checkpoint(path)
    assert not marker.exists()
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(CheckpointError):
        read_checkpoint(tmp_path / "junk.npz")


def _one_line_naming(exc: pytest.ExceptionInfo, path) -> str:
    message = str(exc.value)
    assert str(path) in message and "\n" not in message, message
    return message


def test_a_truncated_file_is_refused_naming_it(tmp_path):
    _, model = _trained("ddpg", seed=2)
    good = tmp_path / "good.npz"
    save_checkpoint(model, good)
    raw = good.read_bytes()
    bad = tmp_path / "truncated.npz"
    # nothing, a zip's local header, half, all but the end-of-central-directory record
    for n in (0, 30, len(raw) // 2, len(raw) - 22, len(raw) - 1):
        bad.write_bytes(raw[:n])
        with pytest.raises(CheckpointError) as exc:
            read_checkpoint(bad)
        assert "not a readable checkpoint" in _one_line_naming(exc, bad)
    replay = tmp_path / "replay.npz"
    save_replay(model.replay_buffer, replay)
    replay.write_bytes(replay.read_bytes()[:-100])
    with pytest.raises(CheckpointError) as exc:
        load_replay(model.replay_buffer, replay)
    _one_line_naming(exc, replay)
    with pytest.raises(CheckpointError, match="no such checkpoint file"):
        read_checkpoint(tmp_path / "missing.npz")


def test_a_bit_flipped_file_is_refused_or_restores_the_same_model(tmp_path):
    """One flipped bit anywhere in the file: the zip's CRC-32 catches it in the arrays and
    the JSON record, the .npy and zip headers are parsed defensively; the flips that pass
    (zip timestamps, header padding) must restore exactly the saved model."""
    config, model = _trained("ddpg", seed=3)
    good = tmp_path / "good.npz"
    save_checkpoint(model, good)
    raw = good.read_bytes()
    fresh = make_agent(config, FakeEnv(length=10), buffer_size=1)
    bad = tmp_path / "flipped.npz"
    rng = np.random.default_rng(0)
    refused = passed = 0
    for pos in range(0, len(raw), 101):
        data = bytearray(raw)
        data[pos] ^= 1 << int(rng.integers(8))
        bad.write_bytes(bytes(data))
        try:
            restore_checkpoint(fresh, read_checkpoint(bad))
        except CheckpointError as err:
            assert str(bad) in str(err) and "\n" not in str(err), (pos, str(err))
            refused += 1
            continue
        _assert_same_state(model, fresh)
        passed += 1
    assert refused > 0.8 * (refused + passed)  # nearly every byte is guarded


def test_a_malformed_record_is_refused_naming_the_file_and_the_field(tmp_path):
    _, model = _trained("ddpg", seed=4)
    good = tmp_path / "good.npz"
    save_checkpoint(model, good)
    state = read_checkpoint(good).state
    arrays = read_checkpoint(good).arrays

    def write(name, record):
        path = tmp_path / name
        blob = np.frombuffer(json.dumps(record).encode(), dtype=np.uint8)
        np.savez(path, **arrays, __state__=blob)
        return path

    path = write("no_steps.npz", {k: v for k, v in state.items() if k != "num_timesteps"})
    with pytest.raises(CheckpointError) as exc:
        read_checkpoint(path)
    assert "malformed record: no num_timesteps" in _one_line_naming(exc, path)
    path = write("steps_text.npz", {**state, "num_timesteps": "many"})
    with pytest.raises(CheckpointError, match="num_timesteps = 'many'"):
        read_checkpoint(path)
    path = write("list.npz", [1, 2])
    with pytest.raises(CheckpointError, match="not a JSON object"):
        read_checkpoint(path)
    path = write("no_optimizers.npz", {k: v for k, v in state.items() if k != "optimizers"})
    with pytest.raises(CheckpointError) as exc:
        restore_checkpoint(model, read_checkpoint(path))
    assert "malformed record: no optimizers" in _one_line_naming(exc, path)
    # a record that points at an array the file lacks
    dangling = json.loads(json.dumps(state).replace('"t0"', '"t999"', 1))
    path = write("dangling.npz", dangling)
    with pytest.raises(CheckpointError) as exc:
        restore_checkpoint(model, read_checkpoint(path))
    assert "damaged record" in _one_line_naming(exc, path) and "t999" in str(exc.value)


def test_a_checkpoint_of_another_net_is_refused_in_one_line(tmp_path):
    config, model = _trained("ddpg", seed=5)
    path = tmp_path / "small.npz"
    save_checkpoint(model, path)
    bigger = make_agent(
        AgentConfig(**{**config.__dict__, "net_arch": (32, 32)}), FakeEnv(length=10)
    )
    with pytest.raises(CheckpointError) as exc:
        restore_checkpoint(bigger, read_checkpoint(path))
    message = _one_line_naming(exc, path)
    assert "does not fit this DDPG model" in message
    assert "size mismatch for actor.mu.0.weight" in message and "more)" in message


def _fill(buffer, n, rng, obs_space):
    def sample():
        if isinstance(buffer, DictReplayBuffer):
            return {
                k: rng.integers(0, 255, (1, *s.shape)).astype(s.dtype)
                for k, s in obs_space.spaces.items()
            }
        return rng.normal(size=(1, *obs_space.shape)).astype(np.float32)

    for _ in range(n):
        buffer.add(
            sample(),
            sample(),
            rng.uniform(-1, 1, (1, 6)).astype(np.float32),
            rng.normal(size=1),
            rng.uniform(size=1) < 0.1,
            [{}],
        )


@pytest.mark.parametrize("n", [7, 23])  # partly filled and wrapped around (capacity 10)
@pytest.mark.parametrize("kind", ["state", "rgbd"])
def test_replay_round_trip(tmp_path, n, kind):
    from gymnasium import spaces

    action = spaces.Box(-1, 1, (6,), np.float32)
    if kind == "rgbd":
        space, cls = rgbd_space(6, 8), DictReplayBuffer
    else:
        space, cls = spaces.Box(-np.inf, np.inf, (47,), np.float32), ReplayBuffer
    a = cls(10, space, action, device="cpu")
    _fill(a, n, np.random.default_rng(n), space)
    save_replay(a, tmp_path / "replay.npz")
    b = cls(10, space, action, device="cpu")
    load_replay(b, tmp_path / "replay.npz")
    assert (b.pos, b.full) == (a.pos, a.full)
    size = 10 if a.full else a.pos
    if kind == "rgbd":
        for key in space.spaces:
            np.testing.assert_array_equal(a.observations[key][:size], b.observations[key][:size])
            np.testing.assert_array_equal(
                a.next_observations[key][:size], b.next_observations[key][:size]
            )
        assert b.observations["depth"].dtype == np.uint16
    else:
        np.testing.assert_array_equal(a.observations[:size], b.observations[:size])
    for name in ("actions", "rewards", "dones", "timeouts"):
        np.testing.assert_array_equal(getattr(a, name)[:size], getattr(b, name)[:size])
    wrong = cls(11, space, action, device="cpu")
    with pytest.raises(CheckpointError, match="does not fit"):
        load_replay(wrong, tmp_path / "replay.npz")


def test_records_round_trip_trees_and_refuse_another_format(tmp_path):
    from cfrs.agents.checkpoints import read_record, save_record

    tree = {
        "weights": {"w": th.arange(6, dtype=th.float32).reshape(2, 3)},
        "data": {"depth": np.arange(4, dtype=np.uint16)},
        "steps": [1, 2],
    }
    save_record(tmp_path / "r.npz", "fmt-a", tree, {"note": "x"})
    back, meta = read_record(tmp_path / "r.npz", "fmt-a")
    assert meta == {"note": "x"} and back["steps"] == [1, 2]
    assert th.equal(back["weights"]["w"], tree["weights"]["w"])
    assert back["data"]["depth"].dtype == np.uint16
    np.testing.assert_array_equal(back["data"]["depth"], [0, 1, 2, 3])
    with pytest.raises(CheckpointError, match="fmt-b"):
        read_record(tmp_path / "r.npz", "fmt-b")
