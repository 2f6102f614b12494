"""`cfrs render`: what the three Kinect cameras see in a seeded scene, and a video of the
scripted reference policy doing the task there.

Files written to ``out`` (each atomically: a crash never leaves half a file behind)
    ``rgb_<camera>.png``    the camera's colour image (width x height)
    ``depth_<camera>.png``  its Kinect depth (range 0.5-4.5 m, optional noise) in a colour map
                            with a colour bar in metres; pixels without a reading are black.
                            The three depth images share one colour scale.
    ``video.mp4|gif``       `cfrs.envs.scripted.ScriptedPolicy` doing ``segment`` in the same
                            scene, one frame per control step, the grasp and placement skills
                            included, one camera or the three side by side
    ``config.toml``         the resolved config

An mp4 is streamed to disk; a gif keeps its frames in memory until the end, so keep gifs short
or small (``max_steps``, ``video_every``, ``width``).
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import tempfile
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from cfrs.atomic import atomic_open, atomic_savefig, atomic_write_text
from cfrs.configuration import ConfigError, to_toml
from cfrs.envs.cameras import KINECT_RANGE

CameraChoice = Literal["kinect_0", "kinect_1", "kinect_2", "all"]
Segment = Literal["full", "reach", "transfer", "return"]


@dataclass(frozen=True)
class RenderConfig:
    """Write the three cameras' RGB and depth images of a seeded scene and a video of the
    scripted policy doing the task in it."""

    out: Path = Path("runs/render")
    """Folder for the images, the video and config.toml (created if missing)."""
    seed: int = 0
    """Seed of the scene (`env.reset(seed=...)`): spool, placement, start and obstacles."""
    n_obstacles: int = 5
    """Boxes on the table (0-10; the paper uses 3-7)."""
    cell: Literal["paper", "cluttered"] = "paper"
    """The work cell: paper or cluttered (stacks in the way, `cfrs.envs.clutter`)."""
    scene: Path | None = None
    """A scene file (`cfrs scene`) to render instead of a seeded layout (its cell)."""
    width: int = 640
    """Image width in pixels (the Kinect's is 640), for the images and the video."""
    height: int = 480
    """Image height in pixels (the Kinect's is 480)."""
    depth_noise: bool = False
    """Apply the Kinect noise model to the depth images (noise growing with the square of the
    depth, 2 percent of the pixels missing)."""
    colormap: str = "turbo"
    """Matplotlib colour map of the depth images (e.g. turbo, viridis)."""
    video: bool = True
    """Write a video of `ScriptedPolicy` doing the task."""
    video_format: Literal["mp4", "gif"] = "mp4"
    """Video container: mp4 (H.264 through imageio-ffmpeg) or gif."""
    fps: int = 25
    """Frames per second of the video (25 = real time at one frame per control step)."""
    video_every: int = 1
    """Keep every n-th frame (fewer frames, a faster video at the same fps)."""
    max_steps: int = 2000
    """Most policy steps of the video's episode (the skills' steps come on top)."""
    video_camera: CameraChoice = "all"
    """Camera of the video, or all three side by side."""
    segment: Segment = "full"
    """Task segment of the video: the full task or one of reach, transfer, return."""

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if not 8 <= value <= 4096:
                raise ConfigError(f"{name} must be in 8..4096 pixels, got {value}")
        for name in ("fps", "video_every", "max_steps"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be at least 1, got {getattr(self, name)}")
        if not 0 <= self.n_obstacles <= 10:
            raise ConfigError(f"n_obstacles must be in 0..10, got {self.n_obstacles}")


# ---- images -------------------------------------------------------------------------------


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def depth_range(depth: np.ndarray) -> tuple[float, float]:
    """Colour-scale limits (m) of depth images: the valid (> 0) readings' extent, rounded
    out to 0.1 m; the Kinect's range when there is no valid pixel."""
    valid = depth[depth > 0]
    if valid.size == 0:
        return KINECT_RANGE
    lo = math.floor(float(valid.min()) * 10) / 10
    hi = math.ceil(float(valid.max()) * 10) / 10
    return lo, max(hi, lo + 0.1)


def write_png(path: Path, image: np.ndarray) -> None:
    import imageio.v3 as iio

    with atomic_open(path, "wb") as fh:
        iio.imwrite(fh, image, extension=".png")


def write_depth_png(
    path: Path, depth: np.ndarray, limits: tuple[float, float], title: str, colormap: str
) -> None:
    """Depth (H, W) in metres as a colour-mapped image with a colour bar; 0 (no reading) is
    black. The image is drawn at its own resolution (tiny images enlarged, nearest pixel)."""
    plt = _pyplot()
    h, w = depth.shape
    scale = max(1, math.ceil(320 / w))
    dpi = 100
    img_w, img_h = w * scale / dpi, h * scale / dpi
    pad_top, bar = 0.3, 1.0  # inches: title, colour bar with its labels
    fig = plt.figure(figsize=(img_w + bar, img_h + pad_top), dpi=dpi)
    fw, fh = img_w + bar, img_h + pad_top
    ax = fig.add_axes((0.0, 0.0, img_w / fw, img_h / fh))
    cmap = plt.get_cmap(colormap).with_extremes(bad="black")
    shown = ax.imshow(
        np.ma.masked_less_equal(depth, 0.0),
        cmap=cmap,
        vmin=limits[0],
        vmax=limits[1],
        interpolation="nearest",
    )
    ax.set_axis_off()
    cax = fig.add_axes((img_w / fw + 0.12 / fw, 0.05, 0.18 / fw, 0.9 * img_h / fh))
    fig.colorbar(shown, cax=cax).set_label("depth (m)")
    fig.text(0.01, 1.0 - 0.05 / fh, title, va="top", fontsize=9)
    atomic_savefig(fig, path, dpi=dpi)
    plt.close(fig)


def write_images(env: Any, config: RenderConfig) -> list[Path]:
    """The three cameras' RGB and depth PNGs of the env's current state."""
    sim = env.unwrapped.sim
    rng = np.random.default_rng(config.seed) if config.depth_noise else None
    rgb, depth = sim.render_rgbd(config.width, config.height, rng, kinect=True)
    limits = depth_range(depth)
    out = Path(config.out)
    written = []
    noise = ", noise" if config.depth_noise else ""
    for k, name in enumerate(sim.camera_names):
        path = out / f"rgb_{name}.png"
        write_png(path, rgb[k])
        written.append(path)
        path = out / f"depth_{name}.png"
        title = f"{name}: Kinect depth{noise} (black: no reading)"
        write_depth_png(path, depth[k], limits, title, config.colormap)
        written.append(path)
    return written


# ---- video --------------------------------------------------------------------------------


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """A temporary file name beside ``path`` with its suffix, for writers that need a file
    name (ffmpeg); renamed over ``path`` when the block succeeds, removed when it fails."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def video_writer(path: Path, fmt: str, fps: int) -> Iterator[Callable[[np.ndarray], None]]:
    """``append(frame)`` for an mp4 (streamed through ffmpeg) or a gif (kept in memory)."""
    import imageio.v2 as iio

    if fmt == "mp4":
        with atomic_path(path) as tmp:
            writer = iio.get_writer(
                tmp, format="FFMPEG", mode="I", fps=fps, macro_block_size=2, quality=8
            )
            try:
                yield _without_fork_warning(writer.append_data)
            finally:
                writer.close()
    else:
        with atomic_open(path, "wb") as fh:
            # GIF frame durations are in ms with 10 ms resolution.
            writer = iio.get_writer(fh, format="GIF", mode="I", duration=1000 / fps, loop=0)
            try:
                yield writer.append_data
            finally:
                writer.close()


def _without_fork_warning(append: Callable[[np.ndarray], None]) -> Callable[[np.ndarray], None]:
    """``append`` with JAX's "os.fork() was called ... deadlock" warning silenced.

    The first frame starts ffmpeg through ``subprocess`` (fork, then exec at once), and JAX,
    when an SBX run has loaded it, warns at every fork. The child runs no Python and no JAX
    before it becomes ffmpeg, so the deadlock the warning is about cannot happen here; any
    other fork still warns."""

    def quiet(frame: np.ndarray) -> None:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", r"os\.fork\(\) was called", RuntimeWarning)
            append(frame)

    return quiet


def camera_indices(sim: Any, camera: str) -> list[int]:
    """Indices into ``sim.camera_names`` of a `CameraChoice` ('all': the three cameras)."""
    names = sim.camera_names
    return list(range(len(names))) if camera == "all" else [names.index(camera)]


def camera_frame(sim: Any, width: int, height: int, cameras: list[int]) -> np.ndarray:
    """One video frame of the simulation's current state: the ``cameras``' colour images
    side by side, padded by a black row/column to even sizes (H.264 needs them)."""
    rgb, _ = sim.render_rgbd(width, height, None, kinect=False)
    frame = np.concatenate([rgb[k] for k in cameras], axis=1)
    if frame.shape[0] % 2 or frame.shape[1] % 2:
        frame = np.pad(frame, ((0, frame.shape[0] % 2), (0, frame.shape[1] % 2), (0, 0)))
    return frame


def caption(frame: np.ndarray, text: str) -> np.ndarray:
    """The frame with ``text`` on a dark strip at its top-left (as is without Pillow)."""
    try:
        from PIL import Image, ImageDraw, ImageFont
    except ImportError:
        return frame
    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image)
    try:  # a scalable font (Pillow >= 10.1), about 1/24 of the frame's height
        font = ImageFont.load_default(size=max(10, frame.shape[0] // 24))
    except TypeError:
        font = ImageFont.load_default()
    box = draw.textbbox((4, 2), text, font=font)
    draw.rectangle((0, 0, box[2] + 4, box[3] + 3), fill=(0, 0, 0))
    draw.text((4, 2), text, fill=(255, 255, 255), font=font)
    return np.asarray(image)


class FrameRecorder:
    """Renders a frame after every physics step call of the simulation (so the scripted
    grasp and placement, which run inside one env step, are filmed too)."""

    def __init__(self, env: Any, config: RenderConfig, append: Callable[[np.ndarray], None]):
        self.env = env.unwrapped
        self.config = config
        self.append = append
        self.cameras = camera_indices(self.env.sim, config.video_camera)
        self.calls = 0
        self.frames = 0

    def capture(self) -> None:
        if self.calls % self.config.video_every == 0:
            c = self.config
            frame = camera_frame(self.env.sim, c.width, c.height, self.cameras)
            e = self.env
            attached = ", spool attached" if e.sim.spool_attached else ""
            task = f"full task, {e.stage}" if e.segment == "full" else e.stage
            text = f"{task}{attached}  t = {e.sim.time:5.2f} s"
            self.append(caption(frame, text))
            self.frames += 1
        self.calls += 1

    def recording(self) -> contextlib.AbstractContextManager[None]:
        """Capture after every `Simulation.step` while the block runs."""
        return self.env.sim.after_each_step(self.capture)


def env_id(segment: str) -> str:
    import gymnasium as gym

    from cfrs.envs import ENV_IDS

    for i in ENV_IDS:
        if gym.spec(i).kwargs.get("segment") == segment:
            return i
    raise ValueError(f"no env id for segment {segment!r}")


def write_video(env: Any, config: RenderConfig) -> tuple[Path, dict]:
    """Run `ScriptedPolicy` for one episode of the seeded scene, filming it. Returns the
    path and a summary of the episode."""
    from cfrs.envs.scripted import ScriptedPolicy

    path = Path(config.out) / f"video.{config.video_format}"
    env.reset(seed=config.seed)
    policy = ScriptedPolicy(env)
    policy.reset()
    summary: dict[str, Any] = {"steps": 0, "success": False, "stages": [], "end": "max_steps"}
    with video_writer(path, config.video_format, config.fps) as append:
        recorder = FrameRecorder(env, config, append)
        recorder.capture()  # the start state
        with recorder.recording():
            for _ in range(config.max_steps):
                _, _, terminated, truncated, info = env.step(policy())
                summary["steps"] += 1
                if "stage_completed" in info:
                    summary["stages"].append(info["stage_completed"])
                if terminated or truncated:
                    summary["success"] = bool(info.get("is_success"))
                    summary["end"] = (
                        "success"
                        if summary["success"]
                        else info.get("failure")
                        or ("collision" if info.get("collision") else "time limit")
                    )
                    break
        summary["frames"] = recorder.frames
    return path, summary


def main(config: RenderConfig) -> int:
    import gymnasium as gym

    os.environ.setdefault("MUJOCO_GL", "egl")  # headless; a no-op once mujoco is imported
    import matplotlib

    if config.colormap not in matplotlib.colormaps:
        raise ConfigError(f"colormap: {config.colormap!r} is not a matplotlib colour map")
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "config.toml", to_toml(config))
    scene = None
    if config.scene is not None:
        from cfrs.envs.scene_file import load_scene

        scene = load_scene(config.scene)
    env = gym.make(
        env_id(config.segment),
        n_obstacles=config.n_obstacles,
        cell=scene.spec.name if scene is not None else config.cell,
        scene=scene,
        camera_width=config.width,
        camera_height=config.height,
        max_episode_steps=config.max_steps,
    )
    try:
        env.reset(seed=config.seed)
        for path in write_images(env, config):
            print(path)
        if config.video:
            try:
                import cfrs.envs.scripted  # noqa: F401
            except ImportError as exc:
                print(
                    f"cfrs render: no video: the scripted policy is not available ({exc}); "
                    "the images were written",
                    file=sys.stderr,
                )
                return 1
            from cfrs.envs.scripted import PlanningError

            try:
                path, summary = write_video(env, config)
            except PlanningError as exc:
                print(f"cfrs render: no video: no plan for this scene: {exc}", file=sys.stderr)
                return 1
            print(path)
            stages = ", ".join(summary["stages"]) or "none"
            print(
                f"  {summary['frames']} frames, {summary['steps']} policy steps, "
                f"stages completed: {stages}; end: {summary['end']}",
                file=sys.stderr,
            )
    finally:
        env.close()
    print(out / "config.toml")
    return 0
