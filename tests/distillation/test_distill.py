"""`cfrs distill`: the DAgger buffer, collection, regression, checkpoints, resume, eval."""

import json
import shutil
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th

import cfrs.envs  # noqa: F401  (registers the ids)
from cfrs import cli
from cfrs.agents.checkpoints import CheckpointError, read_record
from cfrs.agents.student import STUDENT_KEYS
from cfrs.configuration import ConfigError
from cfrs.distillation import distill as D
from cfrs.envs.scripted import RouteFollower
from cfrs.saved_runs.distill_config import (
    DistillConfig,
    layout_seed,
    student_env_kwargs,
    teacher_env_config,
)
from cfrs.saved_runs.envs import make_env
from cfrs.saved_runs.folder import read_jsonl
from cfrs.saved_runs.students import load_student
from cfrs.saved_runs.train_config import EVAL_SEED_BASE
from tests.agents.fakes import rgbd_space
from tests.tiny_runs import tiny_trained_run

SEED = 11


@pytest.fixture(autouse=True)
def one_torch_thread():
    """The runs' default (torch_threads = 1): two threads on a shared CPU are many times
    slower for these small batches."""
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


def _route_env(max_steps: int, image: int = 8):
    config = DistillConfig(renderer="raycast", image_size=image, max_episode_steps=max_steps)
    kwargs = student_env_kwargs(config, teacher_env_config(config))
    return make_env(config.env_id, kwargs)


class ScriptedStudent:
    """A student that always sends `action` and counts its calls (reads only its keys)."""

    keys = tuple(k for k in STUDENT_KEYS if k != "rgb")

    def __init__(self, action=None):
        self.action, self.calls = action, 0

    def predict(self, obs, deterministic=True):
        if self.action is None:
            raise AssertionError("the student must not act with beta = 1")
        assert set(obs) >= set(self.keys)
        self.calls += 1
        return np.asarray(self.action, np.float32), None


# ---- buffer ------------------------------------------------------------------------------------


def test_buffer_is_a_ring_of_the_newest_samples():
    space = gym.spaces.Dict({"joints": gym.spaces.Box(-7, 7, (6,), np.float32)})
    buffer = D.Buffer(space, capacity=5)

    def part(start, n):
        values = np.arange(start, start + n, dtype=np.float32)[:, None].repeat(6, 1)
        return {"joints": values}, values

    buffer.extend(*part(0, 3))
    assert len(buffer) == 3 and buffer.pos == 3
    buffer.extend(*part(3, 4))  # 7 samples in 5 slots: 0 and 1 are gone
    assert len(buffer) == 5 and buffer.pos == 2
    assert sorted(buffer.labels[:, 0].tolist()) == [2, 3, 4, 5, 6]
    obs, labels = buffer.batch(np.arange(5))
    np.testing.assert_array_equal(obs["joints"], labels)
    buffer.extend(*part(10, 12))  # more than fits at once: the newest 5
    assert sorted(buffer.labels[:, 0].tolist()) == [17, 18, 19, 20, 21]


def test_buffer_capacity_by_ram():
    space = gym.spaces.Dict(
        {**rgbd_space(64, 64).spaces, "route": gym.spaces.Box(-1, 1, (7,), np.float32)}
    )
    # rgb 3*64*64*3 + depth 3*64*64*2 + joints 24 + stage 12 + route 28 + label 24 bytes
    assert D.sample_bytes(space) == 36864 + 24576 + 24 + 12 + 28 + 24 == 61528
    assert D.buffer_capacity(space, 0.5, available_bytes=10**9) == 5 * 10**8 // 61528
    assert D.buffer_capacity(space, 1.0, available_bytes=10**12) == D.MAX_BUFFER_SIZE
    with pytest.raises(ConfigError, match="buffer_size"):
        D.buffer_capacity(space, 0.5, available_bytes=1000)


# ---- collection --------------------------------------------------------------------------------


def test_beta_one_executes_the_teacher_and_grows_the_buffer_by_its_steps():
    env = _route_env(max_steps=80)
    seed = layout_seed(SEED, 0)
    rollouts = D.collect(
        env, D.RouteTeacher(env), ScriptedStudent(), 1.0, [seed], np.random.default_rng(0)
    )
    # The teacher's own episode on the same layout, without DAgger.
    alone = _route_env(max_steps=80)
    obs, _ = alone.reset(seed=seed)
    follower = RouteFollower(alone)
    joints, actions = [], []
    while True:
        joints.append(obs["joints"])
        actions.append(follower())
        obs, _, terminated, truncated, info = alone.step(actions[-1])
        if terminated or truncated:
            break
    assert info["is_success"] and rollouts.episodes[0]["success"]
    assert len(rollouts.labels) == len(joints) == rollouts.episodes[0]["length"]
    assert rollouts.student_steps == 0
    np.testing.assert_array_equal(rollouts.obs["joints"], np.stack(joints))
    np.testing.assert_array_equal(rollouts.labels, np.stack(actions))
    assert set(rollouts.obs) == {"depth", "joints", "stage", "route"}  # never the state


def test_the_labels_are_the_teachers_actions_in_the_students_states():
    """beta = 0: the student drives (upwards, away from the route), yet every label is
    the route follower's action in the state reached: by hand from the stored route vector,
    a TCP step of (vector / 2 cm) scaled into [-1, 1] and no tilt (tcp_task)."""
    env = _route_env(max_steps=12)
    student = ScriptedStudent([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    rollouts = D.collect(env, D.RouteTeacher(env), student, 0.0, [5], np.random.default_rng(0))
    assert student.calls == rollouts.student_steps == len(rollouts.labels) == 12
    step = rollouts.obs["route"][:, 4:7] / 0.02
    expected = step / np.maximum(1.0, np.abs(step).max(axis=1, keepdims=True))
    np.testing.assert_allclose(rollouts.labels[:, :3], expected, atol=1e-4)
    np.testing.assert_array_equal(rollouts.labels[:, 3:], 0.0)
    heights = rollouts.obs["route"][:, 6]  # the goal is below and falls further behind
    assert heights[-1] < heights[0]


def test_the_mixture_draws_once_a_step():
    env = _route_env(max_steps=20)
    student = ScriptedStudent(np.zeros(6))
    rollouts = D.collect(env, D.RouteTeacher(env), student, 0.5, [3], np.random.default_rng(42))
    draws = np.random.default_rng(42).random(len(rollouts.labels))
    assert rollouts.student_steps == student.calls == int((draws >= 0.5).sum())


# ---- regression and checkpoints ----------------------------------------------------------------


def _space():
    return gym.spaces.Dict(
        {**rgbd_space(8, 8, rgb=False).spaces, "route": gym.spaces.Box(-1, 1, (7,), np.float32)}
    )


def _filled(space, n=24):
    buffer = D.Buffer(space, 100)
    space.seed(0)
    samples = [space.sample() for _ in range(n)]
    obs = {k: np.stack([s[k] for s in samples]) for k in buffer.obs}
    labels = np.tile(np.array([0.5, -0.5, 0.2, 0.0, 0.1, -0.1], np.float32), (n, 1))
    buffer.extend(obs, labels)
    return buffer


def test_regression_fits_the_labels():
    space = _space()
    config = DistillConfig(features_dim=16, net_arch=(16,))
    student = D.make_student(space, config)
    optimizer = th.optim.Adam(student.parameters(), lr=3e-3)
    buffer = _filled(space)
    first = D.fit(student, optimizer, buffer, 1, 8, th.Generator().manual_seed(0))
    later = D.fit(student, optimizer, buffer, 40, 8, th.Generator().manual_seed(0))
    assert later.action < 0.1 * first.action and later.obstacles is None


def test_student_file_round_trip(tmp_path):
    space = _space()
    config = DistillConfig(features_dim=16, net_arch=(16,))
    student = D.make_student(space, config)
    optimizer = th.optim.Adam(student.parameters(), lr=1e-3)
    D.fit(student, optimizer, _filled(space), 2, 8, th.Generator().manual_seed(0))
    D.save_student(tmp_path / "s.npz", student, optimizer, {"iterations_done": 3})
    tree, meta = D.read_student(tmp_path / "s.npz")
    assert meta == {"iterations_done": 3}
    fresh = D.make_student(space, DistillConfig(features_dim=16, net_arch=(16,), seed=9))
    fresh_opt = th.optim.Adam(fresh.parameters(), lr=1e-3)
    fresh.load_state_dict(tree["student"])
    fresh_opt.load_state_dict(tree["optimizer"])
    for key, value in student.state_dict().items():
        assert th.equal(value, fresh.state_dict()[key]), key
    for i, state in optimizer.state_dict()["state"].items():
        for key, value in state.items():
            assert th.equal(value, fresh_opt.state_dict()["state"][i][key]), (i, key)
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(CheckpointError, match=r"bad\.npz"):
        D.read_student(tmp_path / "bad.npz")


# ---- end to end ----------------------------------------------------------------------------------

TINY = [
    "--renderer", "raycast", "--image-size", "16", "--iterations", "2",
    "--episodes-per-iteration", "1", "--max-episode-steps", "25", "--epochs", "2",
    "--batch-size", "16", "--net-arch", "16", "--features-dim", "16", "--buffer-size", "500",
    "--eval-every", "1", "--eval-episodes", "1", "--final-eval-episodes", "1",
    "--seed", "3",
]  # fmt: skip


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("distill")
    assert cli.main(["distill", *TINY, "--out", str(out)]) == 0
    (run,) = out.iterdir()
    return run


def _assert_a_resume_redoes_the_last_iteration(run: Path) -> None:
    """Killed before its last checkpoint (iteration 2 of 2): the resume gives the same
    student, to the bit."""
    weights, _ = _weights(run)
    for name in ("student.npz", "eval.json", "checkpoints/iter_000002.npz"):
        (run / name).unlink()
    D.distill(DistillConfig(resume=run))
    again, _ = _weights(run)
    for key, value in weights.items():
        assert th.equal(value, again[key]), key


def _weights(run: Path):
    tree, meta = D.read_student(run / "student.npz")
    return tree["student"], meta


def test_cli_run_writes_the_run_folder_and_eval(tiny_run):
    assert tiny_run.name.startswith("TextileReach-v0__distill_route__3__")
    metrics = read_jsonl(tiny_run / "metrics.jsonl")
    assert [m["iteration"] for m in metrics] == [1, 2]
    assert [m["beta"] for m in metrics] == [1.0, 0.5]
    sizes = [m["buffer_size"] for m in metrics]
    assert sizes == [metrics[0]["new_samples"], sum(m["new_samples"] for m in metrics)] == [25, 50]
    assert all(m["env_steps_per_s"] > 0 and m["train_samples_per_s"] > 0 for m in metrics)
    assert [r["iteration"] for r in read_jsonl(tiny_run / "eval_history.jsonl")] == [1, 2]
    result = json.loads((tiny_run / "eval.json").read_text())
    assert result["learning_aids"] == ["distilled", "teacher_route"]
    assert result["algorithm"] == "dagger" and result["obs_mode"] == "rgbd"
    assert result["seed_start"] == EVAL_SEED_BASE and result["records"][0]["seed"] == EVAL_SEED_BASE
    assert result["episodes"] == 1 and result["env_steps"] == 50
    assert [p.name for p in sorted((tiny_run / "checkpoints").iterdir())] == [
        "iter_000001.npz",
        "iter_000002.npz",
    ]
    assert list((tiny_run).glob("events.out.tfevents.*"))
    config = (tiny_run / "config.toml").read_text()
    assert config.startswith("# DistillConfig") and "buffer_size = 500" in config


def test_resume_after_a_kill_repeats_the_lost_iteration(tiny_run, tmp_path):
    """Killed after collecting iteration 2's episodes, before its checkpoint: the resume
    drops the chunk, redoes the iteration and ends with the same weights and buffer."""
    run = Path(shutil.copytree(tiny_run, tmp_path / tiny_run.name))
    weights, meta = _weights(run)
    for name in ("student.npz", "eval.json", "checkpoints/iter_000002.npz"):
        (run / name).unlink()
    metrics = read_jsonl(run / "metrics.jsonl")
    D.distill(DistillConfig(resume=run))
    again, meta_again = _weights(run)
    assert meta_again["buffer_size"] == meta["buffer_size"] == 50
    for key, value in weights.items():
        assert th.equal(value, again[key]), key
    assert [m["iteration"] for m in read_jsonl(run / "metrics.jsonl")] == [1, 2]
    assert read_jsonl(run / "metrics.jsonl")[1]["loss"] == metrics[1]["loss"]
    assert (run / "eval.json").is_file()
    with pytest.raises(ConfigError, match="beta"):
        D.distill(DistillConfig(resume=run, beta=0.2), given=("beta",))


def test_resume_with_more_iterations_continues(tiny_run, tmp_path):
    run = Path(shutil.copytree(tiny_run, tmp_path / tiny_run.name))
    D.distill(
        DistillConfig(resume=run, iterations=3, final_eval_episodes=0),
        given=("iterations", "final_eval_episodes"),
    )
    metrics = read_jsonl(run / "metrics.jsonl")
    assert [m["iteration"] for m in metrics] == [1, 2, 3]
    assert metrics[2]["beta"] == 0.25 and metrics[2]["buffer_size"] == 75
    assert _weights(run)[1]["iterations_done"] == 3


def test_cfrs_eval_runs_a_distilled_student(tiny_run, tmp_path):
    from cfrs.evaluation import evaluate

    result = evaluate.evaluate(
        evaluate.EvalConfig(policy=str(tiny_run), episodes=1, max_steps=3, n_obstacles=(3,))
    )
    assert result["env_id"] == "cfrs/TextileReach-v0" and result["records"][0]["steps"] == 3
    assert result["learning_aids"] == ["distilled", "teacher_route"]
    assert result["trained"][0]["algorithm"] == "dagger"
    assert result["records"][0]["seed"] == EVAL_SEED_BASE
    student, config, _ = load_student(tiny_run)
    assert config.iterations == 2 and student.keys == ("depth", "joints", "stage", "route")


def test_cfrs_eval_runs_a_student_on_the_threads_it_is_given(tiny_run):
    import torch as th

    from cfrs.evaluation import evaluate

    before = th.get_num_threads()
    try:
        for threads in (2, 1):
            evaluate.evaluate(
                evaluate.EvalConfig(
                    policy=str(tiny_run),
                    episodes=1,
                    max_steps=1,
                    n_obstacles=(3,),
                    torch_threads=threads,
                )
            )
            assert th.get_num_threads() == threads
    finally:
        th.set_num_threads(before)


def test_cfrs_eval_perturbs_the_students_cameras_when_asked(tiny_run):
    from cfrs.evaluation import evaluate

    def env_of(**changes):
        config = evaluate.EvalConfig(policy=str(tiny_run), **changes)
        return evaluate.factories(config)[0](3).unwrapped

    plain = env_of()
    assert plain.camera_jitter == (0.0, 0.0) and not plain.depth_noise
    shaken = env_of(camera_jitter=(0.02, 2.0), depth_noise=True)
    assert shaken.camera_jitter == (0.02, 2.0) and shaken.depth_noise
    # Everything else is the env the student was distilled in.
    assert (shaken.camera_width, shaken.obs_mode, shaken.action_mode) == (
        plain.camera_width,
        plain.obs_mode,
        plain.action_mode,
    )
    result = evaluate.evaluate(
        evaluate.EvalConfig(
            policy=str(tiny_run), episodes=1, max_steps=3, n_obstacles=(3,),
            camera_jitter=(0.02, 2.0), depth_noise=True,
        )
    )  # fmt: skip
    assert result["config"]["camera_jitter"] == [0.02, 2.0]
    assert result["config"]["depth_noise"] is True and result["records"][0]["steps"] == 3


def _first_chunk(run: Path):
    from cfrs.agents.checkpoints import read_record

    return read_record(D._chunk_path(run, 0), D.DATASET_FORMAT)[0]


def test_domain_randomisation_changes_the_dagger_images_only(tiny_run, tmp_path):
    """With depth noise and jitter the first iteration (beta 1: the route teacher drives)
    visits the same states with the same labels as the nominal run of the same seed, and
    only the depth images differ; the student is evaluated, and later loaded by cfrs eval,
    on the nominal cameras."""
    from cfrs.evaluation import evaluate

    out = tmp_path / "dr"
    assert cli.main(["distill", *TINY, "--depth-noise", "--camera-jitter", "0.02,2",
                     "--out", str(out)]) == 0  # fmt: skip
    (run,) = out.iterdir()
    assert run.name.startswith("TextileReach-v0__distill_route_dr__3__")
    nominal, shaken = _first_chunk(tiny_run), _first_chunk(run)
    np.testing.assert_array_equal(nominal["labels"], shaken["labels"])
    for key in ("joints", "stage", "route"):
        np.testing.assert_array_equal(nominal["obs"][key], shaken["obs"][key], err_msg=key)
    changed = np.mean(nominal["obs"]["depth"] != shaken["obs"]["depth"])
    assert changed > 0.5, changed  # every pixel moves with its camera, or is noise
    _, meta = _weights(run)
    assert "depth_noise" not in meta["env_kwargs"] and "camera_jitter" not in meta["env_kwargs"]
    assert meta["config"]["camera_jitter"] == [0.02, 2.0] and meta["config"]["depth_noise"]
    plain = evaluate.factories(evaluate.EvalConfig(policy=str(run)))[0](3).unwrapped
    assert plain.camera_jitter == (0.0, 0.0) and not plain.depth_noise


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"camera_jitter": (0.02,)}, "camera_jitter"),
        ({"camera_jitter": (0.02, 90.0)}, "camera_jitter"),
        ({"lighting": 0.5, "renderer": "raycast"}, "lighting.*raycast"),
        ({"lighting": 2.0}, "lighting"),
    ],
)
def test_bad_domain_randomisation_is_refused_by_name(change, match):
    with pytest.raises(ConfigError, match=match):
        DistillConfig(**change)


# ---- a trained teacher ---------------------------------------------------------------------------


@pytest.mark.slow
def test_a_trained_state_teacher_labels_the_state_of_the_image_env(tmp_path):
    """A tiny `cfrs train` state run as the teacher: every label is its action on the state
    vector of the state the student's image env is in (replayed in a state env)."""
    from cfrs.saved_runs.models import load_model

    run = tiny_trained_run(
        tmp_path,
        action_mode="tcp_leg",
        algorithm="ddpg",
        total_steps=20,
        learning_starts=10,
        batch_size=8,
        max_episode_steps=10,
        buffer_size=100,
    )
    config = DistillConfig(teacher=str(run), renderer="raycast", image_size=8)
    taught = teacher_env_config(config)
    env = make_env(config.env_id, student_env_kwargs(config, taught))
    teacher = D.make_teacher(config, env)
    rollouts = D.collect(env, teacher, ScriptedStudent(), 1.0, [4], np.random.default_rng(0))
    model, _ = load_model(run)
    state_env = gym.make(config.env_id, phase_goals=True, action_mode="tcp_leg")
    obs, _ = state_env.reset(seed=4)
    for label in rollouts.labels:
        np.testing.assert_allclose(label, model.predict(obs, deterministic=True)[0], atol=1e-6)
        obs, *_ = state_env.step(label)
    assert len(rollouts.labels) == 10


# ---- the obstacle head (obstacle_aux_weight) -------------------------------------------------


def test_the_obstacle_targets_are_the_privileged_states_nearest_obstacles():
    """d_min and nearest_dir as the state has them, then the three nearest boxes: each row's
    centre is a box of the layout (centre - TCP + TCP), nearest first, its half extents
    that box's; with three boxes on the table no row is padding."""
    from cfrs.envs.observations import obstacle_boxes, state_layout

    env = make_env("cfrs/ClutteredReach-v0", {"obs_mode": "rgbd", "renderer": "raycast",
                                              "camera_width": 8, "camera_height": 8,
                                              "n_obstacles": 3})  # fmt: skip
    env.reset(seed=5)
    cell = env.unwrapped
    target = D.obstacle_targets(cell)
    state = cell.state_observation(obstacles="all")
    layout = state_layout("all")
    assert target.shape == (31,) and target.dtype == np.float32
    assert target[0] == state[layout["d_min"]][0]
    np.testing.assert_array_equal(target[1:4], state[layout["nearest_dir"]])
    tcp = state[layout["tcp_pos"]]
    rows = target[4:].reshape(3, 9)
    assert rows[:, 0].tolist() == [1.0, 1.0, 1.0]
    centres, halves, _ = obstacle_boxes(cell.layout)
    found = []
    for centre, half in zip(rows[:, 1:4] + tcp, rows[:, 4:7], strict=True):
        (k,) = np.flatnonzero(np.all(np.isclose(centres, centre, atol=1e-5), axis=1))
        assert np.allclose(halves[k], half, atol=1e-6)
        found.append(k)
    assert sorted(found) == [0, 1, 2]  # each box once
    env.close()


def test_the_obstacle_head_learns_its_targets_and_its_weight_zero_leaves_it():
    space = _space()
    config = DistillConfig(features_dim=16, net_arch=(16,), obstacle_aux_weight=1.0)
    student = D.make_student(space, config)
    assert student.obstacle_head is not None
    buffer = D.Buffer(space, 100, obstacle_dim=31)
    filled = _filled(space)
    obs = {k: v[:24] for k, v in filled.obs.items()}
    targets = np.tile(np.linspace(-0.5, 0.5, 31, dtype=np.float32), (24, 1))
    with pytest.raises(ValueError, match="obstacles: 24 rows of 31 targets needed, got None"):
        buffer.extend(obs, filled.labels[:24])
    buffer.extend(obs, filled.labels[:24], targets)
    np.testing.assert_array_equal(buffer.obstacles[:24], targets)
    head = [p.detach().clone() for p in student.obstacle_head.parameters()]
    optimizer = th.optim.Adam(student.parameters(), lr=3e-3)
    untouched = D.fit(student, optimizer, buffer, 2, 8, th.Generator().manual_seed(0), 0.0)
    assert untouched.obstacles is None
    for before, after in zip(head, student.obstacle_head.parameters(), strict=True):
        assert th.equal(before, after)  # no gradient reaches it at weight 0
    first = D.fit(student, optimizer, buffer, 1, 8, th.Generator().manual_seed(0), 1.0)
    later = D.fit(student, optimizer, buffer, 40, 8, th.Generator().manual_seed(0), 1.0)
    assert later.obstacles < 0.1 * first.obstacles and later.action < first.action


def test_a_run_with_the_obstacle_head_logs_it_keeps_it_and_resumes(tmp_path):
    out = tmp_path / "aux"
    args = [*TINY, "--obstacle-aux-weight", "0.5", "--out", str(out)]
    assert cli.main(["distill", *args]) == 0
    (run,) = out.iterdir()
    assert run.name.startswith("TextileReach-v0__distill_route_oaux__3__")
    metrics = read_jsonl(run / "metrics.jsonl")
    assert all(m["obstacle_loss"] > 0 for m in metrics)
    result = json.loads((run / "eval.json").read_text())
    assert result["learning_aids"] == ["distilled", "teacher_route", "obstacle_aux"]
    student, config, _ = load_student(run)
    assert config.obstacle_aux_weight == 0.5 and student.obstacle_head is not None
    tree, _ = read_record(run / "dataset" / "iter_000001.npz", D.DATASET_FORMAT)
    assert tree["obstacles"].shape == (len(tree["labels"]), 31)
    # killed before its last checkpoint: the resume refills the targets and redoes the same
    _assert_a_resume_redoes_the_last_iteration(run)
    assert read_jsonl(run / "metrics.jsonl")[1]["obstacle_loss"] == metrics[1]["obstacle_loss"]
    with pytest.raises(ConfigError, match="obstacle_aux_weight: must be >= 0"):
        DistillConfig(obstacle_aux_weight=-1.0)


def test_a_student_whose_action_reads_its_obstacle_estimate_is_named_saved_and_refused_by_td3(
    tmp_path,
):
    out = tmp_path / "o2a"
    args = [*TINY, "--obstacle-aux-weight", "0.5", "--obstacle-to-action", "true"]
    assert cli.main(["distill", *args, "--out", str(out)]) == 0
    (run,) = out.iterdir()
    assert run.name.startswith("TextileReach-v0__distill_route_oaux_o2a__3__")
    student, config, _ = load_student(run)
    assert config.obstacle_to_action and student.obstacle_to_action
    assert student.head[0].in_features == config.features_dim + 4 + 13
    with pytest.raises(ConfigError, match="obstacle_to_action: reads the obstacle head"):
        DistillConfig(obstacle_to_action=True)
    from cfrs.saved_runs.train_config import TrainConfig
    from cfrs.training.train import check_student

    fine_tune = TrainConfig(obs_mode="rgbd", init_student=str(run), route_features="vector")
    with pytest.raises(ConfigError, match="acts on its obstacle head's estimate"):
        check_student(fine_tune)


# ---- the states where looking matters (look_weight) ------------------------------------------


class HalfBlindTeacher(D.RouteTeacher):
    """The route follower, whose action without the boxes is zero: every look gap is the
    norm of its action."""

    def bare_action(self, cell):
        return np.zeros(6, np.float32)


def test_collection_records_each_labels_distance_from_the_action_without_boxes():
    env = _route_env(max_steps=15)
    teacher = HalfBlindTeacher(env)
    rollouts = D.collect(
        env, teacher, ScriptedStudent(), 1.0, [6], np.random.default_rng(0), None,
        teacher.bare_action,
    )  # fmt: skip
    assert rollouts.looks.shape == (15,) and rollouts.looks.dtype == np.float32
    np.testing.assert_allclose(rollouts.looks, np.linalg.norm(rollouts.labels, axis=1), rtol=1e-6)
    assert rollouts.looks.min() > 0
    plain = D.collect(env, teacher, ScriptedStudent(), 1.0, [6], np.random.default_rng(0))
    assert plain.looks is None
    np.testing.assert_array_equal(plain.labels, rollouts.labels)


def test_the_look_weight_pulls_the_fit_towards_the_states_where_looking_matters():
    """The same inputs labelled +a (look gap 0) and -a (look gap 1) in equal numbers: the
    plain regression settles near their mean, zero; with look_weight 3 the second group
    counts 4 to 1, so the fit settles near (4 * -a + a) / 5 = -0.6 a."""
    space = _space()
    filled = _filled(space, n=1)
    n = 32
    obs = {k: np.repeat(v[:1], n, axis=0) for k, v in filled.obs.items()}
    a = np.array([0.5, -0.5, 0.25, 0.0, 0.5, -0.25], np.float32)
    labels = np.concatenate([np.tile(a, (n // 2, 1)), np.tile(-a, (n // 2, 1))])
    looks = np.concatenate([np.zeros(n // 2), np.ones(n // 2)]).astype(np.float32)
    fitted = {}
    for weight in (0.0, 3.0):
        buffer = D.Buffer(space, 100)
        buffer.extend(obs, labels, looks=looks)
        np.testing.assert_array_equal(buffer.looks[:n], looks)
        student = D.make_student(space, DistillConfig(features_dim=16, net_arch=(16,)))
        optimizer = th.optim.Adam(student.parameters(), lr=3e-3)
        D.fit(student, optimizer, buffer, 60, n, th.Generator().manual_seed(0), 0.0, weight)
        fitted[weight], _ = student.predict({k: v[0] for k, v in obs.items()})
    np.testing.assert_allclose(fitted[0.0], 0.0, atol=0.05)
    np.testing.assert_allclose(fitted[3.0], -0.6 * a, atol=0.05)
    with pytest.raises(ValueError, match=r"looks: one per sample \(32\) needed, got \(3,\)"):
        D.Buffer(space, 100).extend(obs, labels, looks=looks[:3])


def test_the_look_weight_is_named_and_refused_where_it_cannot_work():
    from cfrs.saved_runs.distill_config import learning_aids, resolve

    with pytest.raises(ConfigError, match="look_weight: must be >= 0"):
        DistillConfig(look_weight=-1.0, teacher="runs/x")
    with pytest.raises(ConfigError, match=r"look_weight: .*route teacher"):
        DistillConfig(look_weight=1.0)
    config = DistillConfig(look_weight=2.0, teacher="runs/some__clutter_reach__0__1")
    taught = teacher_env_config(DistillConfig())
    assert learning_aids(config, taught)[:3] == [
        "distilled",
        "teacher_clutter_reach",
        "look_weighted",
    ]
    assert resolve(config, taught).exp_name == "distill_clutter_reach_look"


@pytest.mark.slow
def test_a_look_weighted_run_stores_the_gaps_of_a_trained_teacher_and_resumes(tmp_path):
    """A tiny obstacle-set run in the cluttered cell as the teacher: every chunk's look gaps
    are that model's action on the state against its action with the boxes off; the run is
    named, and a resume after
    the last checkpoint was lost refills the gaps and redoes the same weights."""
    from cfrs.saved_runs.models import load_model

    teacher = tiny_trained_run(
        tmp_path / "teacher", env_id="cfrs/ClutteredReach-v0", obstacles="all",
        action_mode="tcp_leg", algorithm="ddpg", total_steps=20,
        learning_starts=10, batch_size=8, max_episode_steps=10, buffer_size=100,
    )  # fmt: skip
    out = tmp_path / "look"
    args = [*TINY, "--teacher", str(teacher), "--env-id", "cfrs/ClutteredReach-v0"]
    args += ["--look-weight", "2", "--out", str(out)]
    args.remove("--max-episode-steps")
    args.remove("25")
    assert cli.main(["distill", *args]) == 0
    (run,) = out.iterdir()
    assert "_look__3__" in run.name
    result = json.loads((run / "eval.json").read_text())
    assert "look_weighted" in result["learning_aids"]
    metrics = read_jsonl(run / "metrics.jsonl")
    tree, _ = read_record(run / "dataset" / "iter_000000.npz", D.DATASET_FORMAT)
    assert tree["looks"].shape == (len(tree["labels"]),)
    assert metrics[0]["look_mean"] == pytest.approx(float(tree["looks"].mean()), rel=1e-6)
    # the gaps by hand: the first episode replayed in a state env
    model, _ = load_model(teacher)
    state_env = gym.make(
        "cfrs/ClutteredReach-v0", phase_goals=True, action_mode="tcp_leg", obstacles="all"
    )
    state, _ = state_env.reset(seed=layout_seed(3, 0))
    for label, look in zip(tree["labels"], tree["looks"], strict=True):
        seen = model.predict(state, deterministic=True)[0]
        bare = model.predict(state_env.unwrapped.state_without_obstacles(), deterministic=True)[0]
        np.testing.assert_allclose(label, seen, atol=1e-6)
        assert look == pytest.approx(float(np.linalg.norm(seen - bare)), abs=1e-5)
        state, *_ = state_env.step(label)
    assert tree["looks"].max() > 0
    _assert_a_resume_redoes_the_last_iteration(run)


# ---- counterfactual clutter (counterfactual_boxes) -------------------------------------------


def test_counterfactual_samples_share_the_state_and_differ_in_the_boxes():
    """Two counterfactuals per visited state: each has the visited state's joints, stage and
    route, fewer boxes in its obstacle targets, and other depth images where a removed box
    was in view; the episode itself is the one collected without them."""
    config = DistillConfig(
        env_id="cfrs/ClutteredReach-v0", renderer="raycast", image_size=16, max_episode_steps=12
    )
    env = make_env(config.env_id, student_env_kwargs(config, teacher_env_config(config)))
    teacher = D.RouteTeacher(env)
    plain = D.collect(env, teacher, ScriptedStudent(), 1.0, [9], np.random.default_rng(0),
                      D.obstacle_targets)  # fmt: skip
    rollouts = D.collect(
        env, teacher, ScriptedStudent(), 1.0, [9], np.random.default_rng(0), D.obstacle_targets,
        counterfactuals=2, counterfactual_rng=np.random.default_rng(5),
    )  # fmt: skip
    n = len(plain.labels)
    assert len(rollouts.labels) == 3 * n and rollouts.episodes == plain.episodes
    visited = np.arange(0, 3 * n, 3)
    np.testing.assert_array_equal(rollouts.labels[visited], plain.labels)
    np.testing.assert_array_equal(rollouts.obs["depth"][visited], plain.obs["depth"])
    boxes = rollouts.obstacles[:, 4::9][:, :3].sum(axis=1)  # masks of the 3 nearest rows
    differ = 0
    for j in range(1, 3):
        for key in ("joints", "stage", "route"):
            np.testing.assert_array_equal(rollouts.obs[key][visited + j], plain.obs[key])
        assert (boxes[visited + j] < boxes[visited]).all()  # 3 boxes: fewer than 3 remain
        differ += (rollouts.obs["depth"][visited + j] != plain.obs["depth"]).any(axis=(1, 2, 3))
    assert differ.sum() >= n
    with pytest.raises(ConfigError, match=r"counterfactual_boxes: must be in 0\.\.8"):
        DistillConfig(counterfactual_boxes=9)
    env.close()
