"""Start-state curriculum: training episodes that begin part-way along the scripted path.

The reach segment's straight line to the goal runs into the beam, so a learner exploring from
the start A meets the collision penalty long before it ever sees the goal, and learns to stand
still (measured: 0 % success for every reward, `benchmarks/RESULTS.md`). `ScriptedStarts`
is the standard remedy for such a detour ("reverse curriculum" / "Backplay": Florensa et al.
2017, Resnick et al. 2018, Salimans and Chen 2018): on reset it lets the scripted reference
controller drive the arm for a random number of steps and hands the episode over from there,
so some episodes begin over the beam or above the goal and the value of those states can
propagate back to A.

What the learner gets from the script is *where episodes start*, nothing else: the scripted
steps are run inside `reset` (joint-space, through `TextileCellEnv.step_joints`, so they work
with either action mode and do not count against the time limit), their transitions and
rewards are not returned, and the agent is never shown the scripted actions. Evaluation
always starts at A (the wrapper is for training envs only). It is nevertheless a use of
privileged knowledge and is reported apart from the paper-faithful runs
(`TrainConfig.scripted_starts`; the run name says so).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from cfrs.envs.scripted import ScriptedPolicy


class ScriptedStarts(gym.Wrapper):
    """With probability `fraction`, begin the episode `k` scripted steps along the path.

    `k` is uniform over the rows of the scripted plan (`ScriptedPolicy.plan`: lift, cross,
    descend to the approach point), 1 <= k < rows, so a hand-over is anywhere from just after
    A to just above the goal and never after the stage is complete (that happens only in the
    servo phase that follows the rows). Should anything end the episode during the hand-over,
    it is reset to A on the same layout. ``info["scripted_start_steps"]`` is k (0: the start
    A); `plan_rows` is the last plan's row count.
    """

    def __init__(self, env: gym.Env, fraction: float) -> None:
        super().__init__(env)
        if not 0.0 <= fraction <= 1.0:
            raise ValueError(f"fraction must be in [0, 1], got {fraction!r}")
        self.fraction = float(fraction)
        self.plan_rows = 0
        self._rng = np.random.default_rng(0)  # reseeded by reset(seed=...)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        obs, info = self.env.reset(seed=seed, options=options)
        if self._rng.random() >= self.fraction:
            return obs, {**info, "scripted_start_steps": 0}
        cell = self.env.unwrapped
        layout = cell.layout
        policy = ScriptedPolicy(cell)
        policy.reset()
        self.plan_rows = len(policy.plan.path)
        if self.plan_rows < 2:
            return obs, {**info, "scripted_start_steps": 0}
        steps = int(self._rng.integers(1, self.plan_rows))
        for _ in range(steps):
            obs, _, terminated, truncated, step_info = cell.step_joints(policy(obs))
            if terminated or truncated or step_info.get("stage_completed"):
                obs, info = self.env.reset(options={**(options or {}), "layout": layout})
                return obs, {**info, "scripted_start_steps": 0}
        info = {**step_info, "layout_seed": info.get("layout_seed")}
        return obs, {**info, "scripted_start_steps": steps}
