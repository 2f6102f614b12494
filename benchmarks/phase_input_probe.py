"""What a trained actor does when the align leg latches, with and without its phase inputs.

    MUJOCO_GL=egl .venv/bin/python benchmarks/phase_input_probe.py \
        --run runs/cfrs/TextileTransfer-v0__...__0__... --model model_last.zip --layouts 3

For each held-out layout (seeds 10 000 000 + k) the run's deterministic policy drives until
the last leg of the route latches. At that state it prints the policy's TCP step and the
step it takes when only the phase fields (`phase`, the CFRS weights, and `route_phase`, the
latched one-hot) are set back to the values of the step before: benchmarks/RESULTS.md
item 25 (an actor that reads "align" first on the last leg extrapolates there). With
`actor_hidden_fields` the two rows are equal by construction.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import cfrs.envs  # noqa: F401  (registers the envs)
from cfrs.envs.cell_env import state_layout
from cfrs.saved_runs.envs import env_kwargs
from cfrs.saved_runs.models import load_model

PHASE_FIELDS = ("phase", "route_phase")


def entry_states(env, model, seed: int, max_steps: int = 500):
    """(state on the step the last leg latched, state of the step before), or None when the
    episode ends first."""
    obs, info = env.reset(seed=seed)
    last_leg = len(env.unwrapped.tracker.route) - 1
    previous = obs
    for _ in range(max_steps):
        if info.get("route_index", 0) == last_leg:
            return obs, previous
        action, _ = model.predict(obs, deterministic=True)
        previous = obs
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return None
    return None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", required=True, help="run folder")
    parser.add_argument("--model", default="model.zip", help="model file in the run folder")
    parser.add_argument("--layouts", type=int, default=3)
    args = parser.parse_args()
    model, config = load_model(f"{args.run}/{args.model}")
    env = gym.make(config.env_id, **env_kwargs(config))
    layout = state_layout()
    for k in range(args.layouts):
        states = entry_states(env, model, 10_000_000 + k)
        if states is None:
            print(f"layout {k}: the episode ended before the last leg")
            continue
        obs, previous = states
        swapped = obs.copy()
        for name in PHASE_FIELDS:
            swapped[layout[name]] = previous[layout[name]]
        step = model.predict(obs, deterministic=True)[0][:3]
        step_swapped = model.predict(swapped, deterministic=True)[0][:3]
        print(
            f"layout {k}: TCP step {np.round(step, 2).tolist()}; with the phase fields of "
            f"the leg before {np.round(step_swapped, 2).tolist()} ({config.action_mode})"
        )


if __name__ == "__main__":
    main()
