"""Speed of the work-cell env, side by side in one process: raw MuJoCo, the env in state mode
(with a per-part cost breakdown), vectorised, Gymnasium's Reacher-v5, and image observations.

Run: `MUJOCO_GL=egl .venv/bin/python benchmarks/env_speed.py [--seconds 3] [--skip-sb3]`.

Every rate is env steps per second (a vector env counts each of its envs' steps), every step
computes the reward and the full info dict, random actions, reset on episode end (the resets are
inside the timing, as in training). Rates are per core: BLAS and Mesa's llvmpipe are pinned to
one thread (`LP_NUM_THREADS=1`; pass `--gl-threads N` to let llvmpipe use N), and each rate is
the best of `--repeats` timed chunks (the machine may be shared). Vector envs use two envs; the
subprocess ones use the `spawn` start method (a forked worker hangs when the parent holds a GL
context). Prints a markdown table for benchmarks/RESULTS.md.
"""

from __future__ import annotations

import os
import sys


def _gl_threads() -> str:
    """``--gl-threads`` read before argparse: llvmpipe reads LP_NUM_THREADS at load time."""
    for i, arg in enumerate(sys.argv):
        if arg.startswith("--gl-threads="):
            return arg.split("=", 1)[1]
        if arg == "--gl-threads" and i + 1 < len(sys.argv):
            return sys.argv[i + 1]
    return "1"


for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
os.environ["LP_NUM_THREADS"] = _gl_threads()  # inherited by spawned workers

import argparse  # noqa: E402
import copy  # noqa: E402
import functools  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from typing import Any, NamedTuple  # noqa: E402

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import cfrs.envs  # noqa: E402, F401  (registers the ids)

ENV_ID = "cfrs/TextileFull-v0"
"""The full task; random actions keep it almost always in its first stage (reach)."""
ENV_SPEC = f"cfrs.envs:{ENV_ID}"
"""Id with its module, so that a spawned worker registers the ids before making the env."""
N_OBSTACLES = 5
"""Middle of the paper's 3-7."""
N_VEC = 2


class Row(NamedTuple):
    name: str
    n_envs: int
    rate: float
    """Env steps per second (all envs together)."""
    target: str = ""
    note: str = ""


# ---- timing helpers -------------------------------------------------------------------------


def best_rate(run: Callable[[int], int], seconds: float, repeats: int) -> float:
    """Steps/s of ``run(n)`` (which performs n units of work and returns how many it did):
    calibrate the chunk so each of ``repeats`` chunks takes about ``seconds / repeats``, then
    take the best chunk."""
    run(1)  # warm-up (first render, first reset)
    n, t = 1, 0.0
    while t < 0.2:
        n *= 2
        t0 = time.perf_counter()
        run(n)
        t = time.perf_counter() - t0
    chunk = max(1, int(n / t * seconds / repeats))
    best = 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        done = run(chunk)
        best = max(best, done / (time.perf_counter() - t0))
    return best


def random_stepper(env: gym.Env, seed: int) -> Callable[[int], int]:
    """``run(n)``: n random steps of a single env, resetting when an episode ends."""
    env.action_space.seed(seed)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    low, high = env.action_space.low, env.action_space.high

    def run(n: int) -> int:
        actions = rng.uniform(low, high, (n, *low.shape)).astype(env.action_space.dtype)
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
        return n

    return run


class Timers:
    """Exclusive seconds per label (a timed call inside another counts only for itself, so the
    parts add up to the total); ``wrap`` times a callable."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self._children: list[float] = []

    def wrap(self, label: str, fn: Callable) -> Callable:
        self.seconds.setdefault(label, 0.0)

        @functools.wraps(fn)
        def timed(*args, **kwargs):
            self._children.append(0.0)
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                dt = time.perf_counter() - t0
                self.seconds[label] += dt - self._children.pop()
                if self._children:
                    self._children[-1] += dt

        return timed


class _TimedCall:
    """Stands in for a callable object (the reward system): times ``__call__``, forwards the
    rest."""

    def __init__(self, inner: Any, timed: Callable) -> None:
        self._inner, self._timed = inner, timed

    def __call__(self, *args, **kwargs):
        return self._timed(*args, **kwargs)

    def __getattr__(self, name: str):
        return getattr(self._inner, name)


def instrument(env: gym.Env, timers: Timers) -> None:
    """Timers around each part of ``TextileCellEnv.step`` (instance attributes shadow the
    methods; nothing in the package is changed)."""
    u = env.unwrapped
    sim = u.sim
    sim.step = timers.wrap(
        "physics (sim.step: mj_step x frame_skip, kinematics, contacts)", sim.step
    )
    sim.min_distance = timers.wrap("min_distance (branch and bound)", sim.min_distance)
    sim.collisions = timers.wrap("collisions (contact filter)", sim.collisions)
    u.costs = _TimedCall(u.costs, timers.wrap("cost terms (CostModel)", u.costs))
    u.rewards = _TimedCall(u.rewards, timers.wrap("reward (cascade)", u.rewards))
    u._observe = timers.wrap("obs + info (phase weights, state vector)", u._observe)
    if u.obs_mode == "rgbd":
        sim.render_rgbd = timers.wrap("render_rgbd (3 cameras, Kinect model)", sim.render_rgbd)
        sim.raycast_depth = timers.wrap("raycast_depth (3 cameras)", sim.raycast_depth)
    u.reset = timers.wrap("reset (layout, IK, forward)", u.reset)


def breakdown(make: Callable[[], gym.Env], steps: int, seed: int) -> tuple[float, list]:
    """(us per step overall, [(part, us per step, share)]) from one instrumented run."""
    env = make()
    timers = Timers()
    instrument(env, timers)
    run = random_stepper(env, seed)
    run(5)
    for k in timers.seconds:
        timers.seconds[k] = 0.0
    t0 = time.perf_counter()
    run(steps)
    total = time.perf_counter() - t0
    env.close()
    parts = [(k, 1e6 * v / steps, v / total) for k, v in timers.seconds.items() if v > 0]
    rest = total - sum(timers.seconds.values())
    parts.append(
        ("rest (action checks, TCP pose, wrappers, Python)", 1e6 * rest / steps, rest / total)
    )
    return 1e6 * total / steps, parts


# ---- sections -------------------------------------------------------------------------------


def raw_mujoco(seconds: float, repeats: int) -> tuple[list[Row], int]:
    """(a) ``mj_step`` on the env's own model, from the state right after a reset (restored
    before every timed chunk), as is and with the two physics changes proposed in the report:
    MuJoCo's sleeping (the spool resting on the table then costs nothing) and no joint
    equalities (the claw's two finger couplings; stand-in for one actuator per finger)."""
    env = gym.make(ENV_ID, n_obstacles=N_OBSTACLES)
    env.reset(seed=0)
    u = env.unwrapped
    m, d0 = u.sim.model, u.sim.data
    d = copy.copy(d0)
    frame_skip = u.frame_skip

    def stepper(nstep: int) -> Callable[[int], int]:
        def run(n: int) -> int:
            mujoco.mj_copyData(d, m, d0)
            for _ in range(n):
                mujoco.mj_step(m, d, nstep=nstep)
            return n

        return run

    dt = m.opt.timestep
    note = f"nv={m.nv}, ngeom={m.ngeom}, dt={dt * 1e3:g} ms, ncon={d0.ncon}"
    rows = [
        Row(
            "(a) raw mj_step, per physics step",
            1,
            best_rate(stepper(1), seconds, repeats),
            "",
            note,
        ),
        Row(
            f"(a) raw mj_step(nstep={frame_skip}), per env step",
            1,
            best_rate(stepper(frame_skip), seconds, repeats),
            "",
            note,
        ),
    ]
    enable, disable = m.opt.enableflags, m.opt.disableflags
    sleep = int(mujoco.mjtEnableBit.mjENBL_SLEEP)
    no_eq = int(mujoco.mjtDisableBit.mjDSBL_EQUALITY)
    for label, flags in (
        ("sleep enabled", (enable | sleep, disable)),
        ("sleep + no claw equalities", (enable | sleep, disable | no_eq)),
    ):
        m.opt.enableflags, m.opt.disableflags = flags
        rate = best_rate(stepper(frame_skip), seconds, repeats)
        rows.append(Row(f"(a) raw mj_step(nstep={frame_skip}), {label}", 1, rate, "", "proposal"))
    m.opt.enableflags, m.opt.disableflags = enable, disable
    env.close()
    return rows, frame_skip


def single_state(seconds: float, repeats: int) -> Row:
    env = gym.make(ENV_ID, n_obstacles=N_OBSTACLES)
    rate = best_rate(random_stepper(env, 1), seconds, repeats)
    env.close()
    return Row("(b) TextileCellEnv state, cfrs reward", 1, rate, ">= 2000: " + _met(rate, 2000))


def single_phase_goals(seconds: float, repeats: int) -> Row:
    """(b) with the shipped phase-goal settings: routes planned at every reset, tcp_task."""
    env = gym.make(ENV_ID, n_obstacles=N_OBSTACLES, phase_goals=True, action_mode="tcp_task")
    rate = best_rate(random_stepper(env, 1), seconds, repeats)
    env.close()
    return Row("(b) ditto, phase goals + tcp_task actions", 1, rate, "")


def _met(rate: float, target: float) -> str:
    return "met" if rate >= target else "MISSED"


def vector_rows(seconds: float, repeats: int, with_sb3: bool) -> list[Row]:
    """(c) two envs in one process and in two worker processes (spawn)."""
    make = functools.partial(gym.make, ENV_SPEC, n_obstacles=N_OBSTACLES)
    rows = []
    candidates: list[tuple[str, Callable[[], Any]]] = [
        ("(c) gymnasium SyncVectorEnv", lambda: gym.vector.SyncVectorEnv([make] * N_VEC)),
        (
            "(c) gymnasium AsyncVectorEnv (spawn)",
            lambda: gym.vector.AsyncVectorEnv([make] * N_VEC, context="spawn"),
        ),
    ]
    for name, build in candidates:
        venv = build()
        venv.reset(seed=0)
        rng = np.random.default_rng(0)

        def run(n: int, venv=venv, rng=rng) -> int:
            for a in rng.uniform(-1, 1, (n, N_VEC, 6)).astype(np.float32):
                venv.step(a)  # autoreset (next-step mode) handles episode ends
            return n * N_VEC

        rows.append(Row(name, N_VEC, best_rate(run, seconds, repeats)))
        venv.close()
    if not with_sb3:
        return rows
    try:
        from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv
    except ImportError:
        return rows
    for name, build in (
        ("(c) SB3 DummyVecEnv", lambda: DummyVecEnv([make] * N_VEC)),
        ("(c) SB3 SubprocVecEnv (spawn)", lambda: SubprocVecEnv([make] * N_VEC, "spawn")),
    ):
        venv = build()
        venv.seed(0)
        venv.reset()
        rng = np.random.default_rng(0)

        def run(n: int, venv=venv, rng=rng) -> int:
            for a in rng.uniform(-1, 1, (n, N_VEC, 6)).astype(np.float32):
                venv.step(a)
            return n * N_VEC

        rows.append(Row(name, N_VEC, best_rate(run, seconds, repeats)))
        venv.close()
    return rows


def reacher(seconds: float, repeats: int) -> Row:
    """(d) Gymnasium's Reacher-v5 (2-link arm, frame_skip 2), the same way."""
    env = gym.make("Reacher-v5")
    rate = best_rate(random_stepper(env, 2), seconds, repeats)
    env.close()
    return Row("(d) gymnasium Reacher-v5", 1, rate, "", "reference")


def image_rows(seconds: float, repeats: int) -> list[Row]:
    """(e) rgbd observations: 3 cameras at 84 x 84 and 640 x 480 (EGL), raycast depth at
    84 x 84."""
    rows = []
    for w, h, renderer, target in (
        (84, 84, "egl", 60),
        (640, 480, "egl", 25),
        (84, 84, "raycast", None),
    ):
        env = gym.make(
            ENV_ID,
            n_obstacles=N_OBSTACLES,
            obs_mode="rgbd",
            camera_width=w,
            camera_height=h,
            renderer=renderer,
        )
        rate = best_rate(random_stepper(env, 3), seconds, repeats)
        env.close()
        what = "RGB + depth" if renderer == "egl" else "depth only"
        rows.append(
            Row(
                f"(e) rgbd 3 x {w} x {h}, {renderer}",
                1,
                rate,
                f">= {target}: {_met(rate, target)}" if target else "",
                what,
            )
        )
    return rows


# ---- a prototype of the proposed render path -------------------------------------------------


class OneRenderRGBD:
    """What `Simulation.render_rgbd` could do (proposal, measured here): an offscreen buffer
    of exactly the image size, and one `mjr_render` per camera whose colour and depth buffers
    are read together (instead of a second, depth-only render), depth linearised in float32."""

    def __init__(self, sim, width: int, height: int) -> None:
        m = sim.model
        self.sim, self.w, self.h = sim, width, height
        saved = m.vis.global_.offwidth, m.vis.global_.offheight
        m.vis.global_.offwidth, m.vis.global_.offheight = width, height
        try:
            self.r = mujoco.Renderer(m, height=height, width=width)
        finally:
            m.vis.global_.offwidth, m.vis.global_.offheight = saved
        for flag in (
            mujoco.mjtRndFlag.mjRND_SHADOW,
            mujoco.mjtRndFlag.mjRND_REFLECTION,
            mujoco.mjtRndFlag.mjRND_SKYBOX,
        ):
            self.r.scene.flags[flag] = False
        self.rect = mujoco.MjrRect(0, 0, width, height)
        near = np.float32(m.vis.map.znear * m.stat.extent)
        far = np.float32(m.vis.map.zfar * m.stat.extent)
        # Reverse-Z projection (MuJoCo >= 3.3): window depth z maps to d / (z + c).
        self.c = np.float32(-0.5) * (-(far + near) / (far - near)) - np.float32(0.5)
        self.d = np.float32(-0.5) * (-(np.float32(2) * far * near) / (far - near))
        self.option = mujoco.MjvOption()
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FIXED

    def __call__(self) -> tuple[np.ndarray, np.ndarray]:
        sim, r = self.sim, self.r
        n = len(sim.camera_ids)
        rgb = np.empty((n, self.h, self.w, 3), np.uint8)
        zbuf = np.empty((n, self.h, self.w), np.float32)
        r._gl_context.make_current()
        ctx = r._mjr_context
        for k, cam in enumerate(sim.camera_ids):
            self.camera.fixedcamid = cam
            mujoco.mjv_updateScene(
                sim.model,
                sim.data,
                self.option,
                None,
                self.camera,
                mujoco.mjtCatBit.mjCAT_ALL,
                r.scene,
            )
            mujoco.mjr_render(self.rect, r.scene, ctx)
            mujoco.mjr_readPixels(rgb[k], zbuf[k], self.rect, ctx)
        zbuf += self.c
        np.divide(self.d, zbuf, out=zbuf)
        return np.ascontiguousarray(rgb[:, ::-1]), np.ascontiguousarray(zbuf[:, ::-1])

    def close(self) -> None:
        self.r.close()


def depth_mm_current(depth: np.ndarray) -> np.ndarray:
    """Today's path from true depth to the observation: `cameras.kinect_depth` (float64),
    then `TextileCellEnv._images`' uint16 millimetres."""
    from cfrs.envs.cameras import kinect_depth

    z = kinect_depth(depth, None)
    return np.round(np.clip(z, 0.0, 65.535) * 1000.0).astype(np.uint16)


def depth_mm_float32(depth: np.ndarray, lo: float = 0.5, hi: float = 4.5) -> np.ndarray:
    """The same in float32, in place, fused (proposal)."""
    mm = np.multiply(depth, np.float32(1000.0))
    mm[(depth < lo) | (depth > hi)] = 0.0
    return np.rint(mm, out=mm).astype(np.uint16)


def render_paths(seconds: float, repeats: int) -> tuple[list[Row], list[str], str]:
    """The current `render_rgbd` against the prototype on the same scene (images compared),
    also with an untextured floor; and the depth post-processing, current and float32."""
    env = gym.make(ENV_ID, n_obstacles=N_OBSTACLES)
    env.reset(seed=0)
    sim = env.unwrapped.sim
    m = sim.model
    rows, notes, gl = [], [], "unknown"

    def repeat(fn: Callable) -> Callable[[int], int]:
        def run(n: int) -> int:
            for _ in range(n):
                fn()
            return n

        return run

    for w, h in ((84, 84), (640, 480)):
        current = best_rate(repeat(lambda w=w, h=h: sim.render_rgbd(w, h, None)), seconds, repeats)
        proto = OneRenderRGBD(sim, w, h)
        fast = best_rate(repeat(proto), seconds, repeats)
        gl = gl_renderer()
        rgb0, depth0 = sim.render_rgbd(w, h, None, kinect=False)
        rgb1, depth1 = proto()
        floor = sim.floor_geom
        matid, rgba = int(m.geom_matid[floor]), m.geom_rgba[floor].copy()
        m.geom_matid[floor], m.geom_rgba[floor] = -1, (0.41, 0.42, 0.44, 1.0)
        plain = best_rate(repeat(proto), seconds, repeats)
        m.geom_matid[floor], m.geom_rgba[floor] = matid, rgba
        proto.close()
        rows += [
            Row(f"render only: current render_rgbd {w}x{h}", 1, current, "", "3 cams, Kinect"),
            Row(f"render only: one render per camera, {w}x{h} buffer", 1, fast, "", "proposal"),
            Row(f"render only: ditto, untextured floor, {w}x{h}", 1, plain, "", "proposal"),
        ]
        rel = np.abs(depth0 - depth1) / np.maximum(depth0, 1e-6)
        rgb_diff = np.abs(rgb0.astype(int) - rgb1).mean()
        notes.append(
            f"{w}x{h} prototype vs current: max relative depth difference {rel.max():.1e}, "
            f"mean |RGB difference| {rgb_diff:.3f} / 255"
        )
        if (w, h) == (640, 480):
            t_now = 1.0 / best_rate(repeat(lambda d=depth0: depth_mm_current(d)), 1.0, repeats)
            t_new = 1.0 / best_rate(repeat(lambda d=depth0: depth_mm_float32(d)), 1.0, repeats)
            same = np.mean(depth_mm_current(depth0) == depth_mm_float32(depth0))
            notes.append(
                f"640x480 depth post-processing (3 cams, no noise): kinect_depth + uint16 "
                f"{1e3 * t_now:.1f} ms now, fused float32 {1e3 * t_new:.1f} ms "
                f"({100 * same:.3f}% of pixels identical, the rest 1 mm apart)"
            )
    env.close()
    return rows, notes, gl


# ---- report ---------------------------------------------------------------------------------


def machine_info() -> list[str]:
    model = "unknown"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    versions = [
        f"Python {platform.python_version()}",
        f"NumPy {np.__version__}",
        f"MuJoCo {mujoco.__version__}",
        f"Gymnasium {gym.__version__}",
    ]
    try:
        import stable_baselines3

        versions.append(f"SB3 {stable_baselines3.__version__}")
    except ImportError:
        pass
    return [
        f"- CPU: {model}, {os.cpu_count()} cores ({len(os.sched_getaffinity(0))} usable), "
        f"{platform.machine()}, {platform.system()} {platform.release()}",
        "- " + ", ".join(versions),
        f"- MUJOCO_GL={os.environ['MUJOCO_GL']}, LP_NUM_THREADS={os.environ['LP_NUM_THREADS']}, "
        f"OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']}",
    ]


def gl_renderer() -> str:
    try:
        from OpenGL import GL

        text = GL.glGetString(GL.GL_RENDERER)
        return text.decode() if text else "unknown"
    except Exception as exc:  # no current context or no PyOpenGL: say so, do not fail
        return f"unknown ({type(exc).__name__})"


def loadavg() -> str:
    try:
        with open("/proc/loadavg") as fh:
            return " ".join(fh.read().split()[:3])
    except OSError:
        return "unknown"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=3.0, help="timed seconds per row")
    parser.add_argument("--repeats", type=int, default=3, help="chunks per row (best kept)")
    parser.add_argument("--profile-steps", type=int, default=3000, help="steps of the breakdown")
    parser.add_argument("--gl-threads", default="1", help="llvmpipe threads (LP_NUM_THREADS)")
    parser.add_argument("--skip-sb3", action="store_true", help="leave out the SB3 vector envs")
    parser.add_argument("--skip-vector", action="store_true", help="leave out (c)")
    args = parser.parse_args()
    s, r = args.seconds, args.repeats
    load_start = loadavg()
    t_start = time.perf_counter()

    rows, frame_skip = raw_mujoco(s, r)
    rows.append(single_state(s, r))
    rows.append(single_phase_goals(s, r))
    us_state, parts_state = breakdown(
        lambda: gym.make(ENV_ID, n_obstacles=N_OBSTACLES), args.profile_steps, 4
    )
    if not args.skip_vector:
        rows += vector_rows(s, r, not args.skip_sb3)
    rows.append(reacher(s, r))
    rows += image_rows(s, r)
    image_parts = []
    for w, h, steps in ((84, 84, 60), (640, 480, 30)):
        us, parts = breakdown(
            lambda w=w, h=h: gym.make(
                ENV_ID, n_obstacles=N_OBSTACLES, obs_mode="rgbd", camera_width=w, camera_height=h
            ),
            steps,
            5,
        )
        image_parts.append((f"rgbd 3 x {w} x {h} (egl)", us, parts))
    render_rows, render_notes, gl = render_paths(s, r)
    rows += render_rows
    load_end = loadavg()
    elapsed = time.perf_counter() - t_start

    print("## Work-cell env speed\n")
    print(f"`.venv/bin/python benchmarks/env_speed.py --seconds {s:g} --repeats {r}`\n")
    print("\n".join(machine_info()))
    print(f"- OpenGL: {gl}")
    print(f"- load average (1/5/15 min): {load_start} at the start, {load_end} at the end")
    print(f"- env: {ENV_ID}, n_obstacles={N_OBSTACLES}, frame_skip={frame_skip}, random actions")
    print(f"- whole run: {elapsed:.0f} s\n")
    print("| what | envs | env steps/s | us per env step | target |")
    print("|---|---:|---:|---:|---|")
    for row in rows:
        note = f" ({row.note})" if row.note else ""
        print(
            f"| {row.name}{note} | {row.n_envs} | {row.rate:,.0f} | "
            f"{1e6 / row.rate * row.n_envs:,.1f} | {row.target} |"
        )
    for title, us, parts in [("state mode", us_state, parts_state), *image_parts]:
        print(f"\n### Where a step goes: {title}, {us:,.1f} us per step (instrumented run)\n")
        print("| part | us per step | share |")
        print("|---|---:|---:|")
        for name, us_part, share in sorted(parts, key=lambda p: -p[1]):
            print(f"| {name} | {us_part:,.1f} | {100 * share:.1f}% |")
    print()
    for note in render_notes:
        print(f"- {note}")


if __name__ == "__main__":
    main()
