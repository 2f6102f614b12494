"""`cfrs render`: the images are the simulation's own pixels, the depth colours follow the
colour bar, the spool shows up red, and a short gif of the scripted policy can be read back."""

import os

# mujoco picks its OpenGL backend when it is first imported; EGL renders without a display.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

import math

import gymnasium as gym
import imageio.v3 as iio
import numpy as np
import pytest

import cfrs.envs  # noqa: F401  (registers the ids)
from cfrs.cli import main
from cfrs.viz.render import RenderConfig, depth_range

pytestmark = pytest.mark.render

W, H = 64, 48
CAMERAS = ("kinect_0", "kinect_1", "kinect_2")


def reference_images(seed: int = 0, n_obstacles: int = 5):
    """RGB and Kinect depth of the seeded scene, straight from the simulation."""
    env = gym.make("cfrs/TextileFull-v0", n_obstacles=n_obstacles)
    try:
        env.reset(seed=seed)
        return env.unwrapped.sim.render_rgbd(W, H, None, kinect=True)
    finally:
        env.close()


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    out = tmp_path_factory.mktemp("render")
    code = main(
        ["render", "--out", str(out), "--width", str(W), "--height", str(H), "--video", "false"]
    )
    assert code == 0
    return out


def test_writes_six_pngs_and_the_config(rendered, capsys):
    pngs = sorted(p.name for p in rendered.glob("*.png"))
    assert pngs == sorted([f"rgb_{c}.png" for c in CAMERAS] + [f"depth_{c}.png" for c in CAMERAS])
    assert (rendered / "config.toml").read_text().count("width = 64") == 1
    assert not list(rendered.glob(".*"))  # no temporary files left behind


def test_rgb_pngs_are_the_simulations_pixels_and_show_the_red_spool(rendered):
    rgb, _ = reference_images()
    red = []
    for k, cam in enumerate(CAMERAS):
        image = iio.imread(rendered / f"rgb_{cam}.png")
        assert image.shape == (H, W, 3)
        np.testing.assert_array_equal(image, rgb[k])
        assert image.std() > 10  # not a constant image
        r, g, b = (image[..., i].astype(int) for i in range(3))
        red.append(int(np.sum((r > 140) & (g < 70) & (b < 70))))
    assert max(red) >= 2, red  # the spool (material spool_red, 0.86 0.08 0.07)


def test_depth_png_colours_follow_the_colour_bar(rendered):
    import matplotlib

    _, depth = reference_images()
    lo, hi = depth_range(depth)
    assert 0.5 <= lo < hi <= 4.5
    cmap = matplotlib.colormaps[RenderConfig().colormap]
    scale = math.ceil(320 / W)  # tiny images are enlarged by whole pixels
    for k, cam in enumerate(CAMERAS):
        figure = iio.imread(rendered / f"depth_{cam}.png")[..., :3].astype(float)
        # The image sits at the figure's bottom-left corner; sample each pixel's centre.
        rows = figure.shape[0] - H * scale + scale * np.arange(H) + scale // 2
        cols = scale * np.arange(W) + scale // 2
        shown = figure[np.ix_(rows, cols)] / 255.0
        d = depth[k]
        expected = np.where(
            (d > 0)[..., None], cmap(np.clip((d - lo) / (hi - lo), 0, 1))[..., :3], 0.0
        )
        close = np.abs(shown - expected).max(axis=-1) < 0.05
        assert close.mean() > 0.97, (cam, close.mean())
        valid = d > 0
        assert valid.mean() > 0.5  # mostly readings, not black
        assert shown[valid].max(axis=-1).min() > 0.05  # every reading is drawn in colour


def test_short_gif_of_the_scripted_policy(tmp_path):
    steps = 3
    code = main(
        [
            "render",
            "--out",
            str(tmp_path),
            "--width",
            str(W),
            "--height",
            str(H),
            "--video-format",
            "gif",
            "--max-steps",
            str(steps),
        ]
    )
    assert code == 0
    frames = iio.imread(tmp_path / "video.gif")
    # The start state, then one frame per control step (no skill runs in the first steps).
    assert frames.shape[0] == 1 + steps
    assert frames.shape[1:3] == (H, 3 * W)
    rgb, _ = reference_images()
    below_caption = slice(H // 2, H)
    first = frames[0, below_caption, :, :3].astype(int)
    tiled = np.concatenate(list(rgb), axis=1)[below_caption].astype(int)
    assert np.abs(first - tiled).mean() < 12  # the gif's palette costs a little colour


def test_help_and_bad_values(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["render", "--help"])
    assert exit_info.value.code == 0
    assert "--video-camera" in capsys.readouterr().out
    assert main(["render", "--out", str(tmp_path), "--colormap", "no-such-map"]) == 2
    assert main(["render", "--out", str(tmp_path), "--video-camera", "kinect_9"]) == 2
    with pytest.raises(ValueError, match="width"):
        RenderConfig(width=2)
    with pytest.raises(ValueError, match="fps"):
        RenderConfig(fps=0)
