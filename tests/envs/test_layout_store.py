"""The disk store of seeded cluttered layouts: a stored reset is the reset it replaces, a bad
or foreign entry is drawn again, and the fingerprint follows the code."""

from __future__ import annotations

import dataclasses
import json
import warnings

import numpy as np
import pytest

from cfrs.envs import layout_draws, layout_store
from cfrs.envs.cell_env import TextileCellEnv
from cfrs.envs.layout import CLUTTERED, Box, Layout
from cfrs.envs.layout_store import LayoutStore

FIELDS = ("spool_xy", "place_xy", "start_tcp", "obstacles", "obstacle_sizes", "obstacle_bottoms")


@pytest.fixture
def store(tmp_path, monkeypatch):
    """A fresh store in tmp_path as the process's store, and an empty in-process cache."""
    monkeypatch.setenv(layout_store.CACHE_VARIABLE, str(tmp_path / "layouts"))
    layout_store.default_store.cache_clear()
    layout_draws.LAYOUT_CACHE.clear()
    yield layout_store.default_store()
    layout_store.default_store.cache_clear()
    layout_draws.LAYOUT_CACHE.clear()


def _reset(seed: int, n: int = 4):
    env = TextileCellEnv("reach", cell="cluttered", n_obstacles=n, camera_jitter=(0.0, 0.0))
    obs, _ = env.reset(seed=seed)
    after = env.np_random.random()
    layout = env.layout
    env.close()
    return obs, after, layout


def test_a_stored_reset_is_the_reset_it_replaces_and_draws_nothing(store, monkeypatch):
    drawn_obs, drawn_after, drawn = _reset(91)
    assert store.path(CLUTTERED, 4, 91).is_file()
    layout_draws.LAYOUT_CACHE.clear()  # another process: only the disk has it

    def no_draw(*_):
        raise AssertionError("drew a layout the store holds")

    monkeypatch.setattr("cfrs.envs.clutter.ClutterSampler.sample", no_draw)
    obs, after, layout = _reset(91)
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(layout, name), getattr(drawn, name))
    np.testing.assert_array_equal(obs, drawn_obs)
    assert after == drawn_after  # the generator goes on exactly as after the draw


def test_turned_off_it_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv(layout_store.CACHE_VARIABLE, "off")
    layout_store.default_store.cache_clear()
    assert layout_store.default_store() is None
    monkeypatch.setenv(layout_store.CACHE_VARIABLE, str(tmp_path / "s"))
    layout_store.default_store.cache_clear()
    assert layout_store.default_store().root.parent == tmp_path / "s"
    layout_store.default_store.cache_clear()


def test_a_torn_or_foreign_entry_is_drawn_again_and_overwritten(store):
    _, after, drawn = _reset(92)
    path = store.path(CLUTTERED, 4, 92)
    path.write_text('{"layout": {"spool_xy": [0.1')  # torn
    layout_draws.LAYOUT_CACHE.clear()
    _, again, layout = _reset(92)
    assert again == after
    np.testing.assert_array_equal(layout.obstacles, drawn.obstacles)
    assert json.loads(path.read_text())["layout"]["obstacles"] == drawn.obstacles.tolist()
    # an entry of another obstacle count under this key is not used either
    entry = json.loads(path.read_text())
    entry["layout"]["obstacles"] = entry["layout"]["obstacles"][:2]
    path.write_text(json.dumps(entry))
    assert store.load(CLUTTERED, 4, 92) is None


def test_entries_round_trip_every_float_bit_for_bit(tmp_path):
    s = LayoutStore(tmp_path, fingerprint="f")
    rng = np.random.default_rng(5)
    layout = Layout(
        rng.random(2) / 3, rng.random(2) / 7, rng.random(3) / 11, rng.random((3, 3)) / 13,
        CLUTTERED, rng.random((3, 3)) / 17, rng.random(3) / 19,
    )  # fmt: skip
    s.store(CLUTTERED, 3, 1, layout, rng.bit_generator.state)
    back, state = s.load(CLUTTERED, 3, 1)
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(back, name), getattr(layout, name))
    assert state == rng.bit_generator.state


def test_a_changed_cell_gets_its_own_entries(tmp_path):
    other = dataclasses.replace(CLUTTERED, platform=Box((-0.2, 0.3, 0.0), (0.75, 0.95, 0.61)))
    s = LayoutStore(tmp_path, fingerprint="f")
    assert other.name == CLUTTERED.name
    assert s.path(other, 4, 1) != s.path(CLUTTERED, 4, 1)


def test_the_fingerprint_follows_every_file_of_the_package(tmp_path):
    package = tmp_path / "envs"
    (package / "assets").mkdir(parents=True)
    (package / "a.py").write_text("x = 1\n")
    (package / "assets" / "cell.xml").write_text("<mujoco/>")
    first = layout_store.code_fingerprint(package)
    (package / "assets" / "cell.xml").write_text("<mujoco />")
    layout_store.code_fingerprint.cache_clear()
    second = layout_store.code_fingerprint(package)
    (package / "a.py").write_text("x = 2\n")
    layout_store.code_fingerprint.cache_clear()
    third = layout_store.code_fingerprint(package)
    layout_store.code_fingerprint.cache_clear()
    assert len({first, second, third}) == 3
    assert layout_store.code_fingerprint() == layout_store.code_fingerprint(
        layout_store.ENVS_PACKAGE
    )


def test_an_unwritable_store_warns_once_and_the_draw_goes_on(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    s = LayoutStore(blocker, fingerprint="f")
    layout = Layout(np.zeros(2), np.zeros(2), np.zeros(3), np.zeros((0, 3)), CLUTTERED)
    with pytest.warns(UserWarning, match="not written"):
        s.store(CLUTTERED, 0, 1, layout, {"state": 1})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s.store(CLUTTERED, 0, 2, layout, {"state": 1})
    assert s.load(CLUTTERED, 0, 1) is None
