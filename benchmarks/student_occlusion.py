"""Which pixels move an RGB-D student's action: occlusion maps over its three cameras.

    MUJOCO_GL=egl .venv/bin/python benchmarks/student_occlusion.py \
        --run runs/distill_clutter/ClutteredReach-v0__distill_... --seed 10000004 \
        --n-obstacles 7 --steps 0,10,20 --patch 8 --out benchmarks/student_occlusion.png

The student drives one held-out episode (seed, obstacle count). At each listed step its
observation is taken as it is, and then again with one square patch of one camera set to
zero (depth 0 is a missing pixel; RGB black), for every patch position of every camera
(Zeiler and Fergus 2014). The map is the largest change of any action component the patch
causes, drawn over that camera's RGB image (or its depth). A student that looks at the
stacks in its way has bright patches on them; one that follows its route alone has a dark
map. Writes one PNG (a row per step, a column per camera) and prints the largest change per
camera.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import cfrs.envs  # noqa: F401  (registers the envs)
from cfrs.evaluation.evaluate import EvalConfig, factories


def occlusion_maps(policy, obs: dict, patch: int) -> np.ndarray:
    """(cameras, H / patch, W / patch) largest action change per zeroed patch."""
    base = policy(obs)
    cameras, height, width = obs["depth"].shape
    maps = np.zeros((cameras, height // patch, width // patch))
    for c in range(cameras):
        for i in range(height // patch):
            for j in range(width // patch):
                occluded = {k: v.copy() for k, v in obs.items()}
                window = (c, slice(i * patch, (i + 1) * patch), slice(j * patch, (j + 1) * patch))
                occluded["depth"][window] = 0
                if "rgb" in occluded:
                    occluded["rgb"][window] = 0
                maps[c, i, j] = np.abs(policy(occluded) - base).max()
    return maps


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--run", required=True, help="a cfrs distill run folder")
    p.add_argument("--seed", type=int, default=10_000_004)
    p.add_argument("--n-obstacles", type=int, default=7)
    p.add_argument("--steps", default="0,10,20", help="env steps at which to map")
    p.add_argument("--patch", type=int, default=8, help="patch side in pixels")
    p.add_argument("--out", type=Path, required=True, help="PNG file")
    args = p.parse_args()
    steps = sorted({int(s) for s in args.steps.split(",")})
    env_factory, policy_factory, _ = factories(EvalConfig(policy=args.run))
    env = env_factory(args.n_obstacles)
    policy = policy_factory(env, args.seed)
    policy.reset(args.seed)
    obs, _ = env.reset(seed=args.seed)
    if not isinstance(obs, dict) or "depth" not in obs:
        raise SystemExit(f"{args.run}: not an rgbd policy (no cameras to occlude)")
    taken: list[tuple[int, dict, np.ndarray]] = []
    for t in range(max(steps) + 1):
        if t in steps:
            taken.append((t, obs, occlusion_maps(policy, obs, args.patch)))
            print(f"step {t}: largest action change per camera", taken[-1][2].max(axis=(1, 2)))
        obs, _, terminated, truncated, _ = env.step(policy(obs))
        if terminated or truncated:
            break
    env.close()

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cameras = taken[0][1]["depth"].shape[0]
    top = max(m.max() for _, _, m in taken) or 1.0
    fig, axes = plt.subplots(len(taken), cameras, figsize=(3.2 * cameras, 3.2 * len(taken)))
    axes = np.atleast_2d(axes)
    for row, (t, seen, maps) in enumerate(taken):
        for c in range(cameras):
            ax = axes[row, c]
            image = seen["rgb"][c] if "rgb" in seen else seen["depth"][c]
            ax.imshow(image, cmap=None if "rgb" in seen else "gray")
            h, w = seen["depth"].shape[1:]
            ax.imshow(maps[c], cmap="inferno", alpha=0.55, vmin=0, vmax=top, extent=(0, w, h, 0))
            ax.set_title(f"step {t}, kinect_{c}", fontsize=9)
            ax.axis("off")
    fig.suptitle(f"largest action change when a {args.patch} px patch is zeroed (max {top:.2f})")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=80)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
