"""The env's action modes, in a module of their own: `cell_env` and the scripted controllers
(`scripted`, which `cell_env` uses for its routes) both read them, and neither imports the
other for it."""

from __future__ import annotations

ACTION_MODES: tuple[str, ...] = ("joint", "tcp", "tcp_task", "tcp_leg")
"""joint: joint-target deltas (the paper's); tcp: a TCP twist; tcp_task: a TCP step and a
bounded tool tilt about the goal orientation (`tcp_actions.twist_of_task_action`);
tcp_leg: tcp_task with the step in the active leg's frame (`tcp_actions.leg_frame`)."""
TCP_STEP_MODES: tuple[str, ...] = ("tcp_task", "tcp_leg")
"""The modes whose action is a TCP step and a tilt: one action space in two frames."""
