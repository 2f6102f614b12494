"""`cfrs.envs`: the textile work cell. Env ids are registered here, in one place.

Importing this package registers the ids with Gymnasium (``import cfrs.envs`` or
``gymnasium.register_envs(cfrs.envs)``, then ``gymnasium.make("cfrs/TextileReach-v0")``;
or in one go ``gymnasium.make("cfrs.envs:cfrs/TextileReach-v0")``). MuJoCo is imported only
when an env is made.
"""

from __future__ import annotations

import gymnasium

MAX_EPISODE_STEPS = 2000
"""Table 5's maximum steps per episode."""

_SEGMENT_OF_ID = {
    "cfrs/TextileFull-v0": "full",
    "cfrs/TextileReach-v0": "reach",
    "cfrs/TextileTransfer-v0": "transfer",
    "cfrs/TextileReturn-v0": "return",
}
_CLUTTERED_ID = {
    "cfrs/ClutteredFull-v0": "full",
    "cfrs/ClutteredReach-v0": "reach",
    "cfrs/ClutteredTransfer-v0": "transfer",
    "cfrs/ClutteredReturn-v0": "return",
}
ENV_IDS: tuple[str, ...] = (*_SEGMENT_OF_ID, *_CLUTTERED_ID)
"""Every registered env id: the full task (segment 0) and segments 1-3, in the paper's cell
(``Textile*``) and in the cluttered cell (``Cluttered*``: ``cell="cluttered"``)."""


def register_envs() -> None:
    """Register the ids (idempotent)."""
    ids = [(i, {"segment": s}) for i, s in _SEGMENT_OF_ID.items()]
    ids += [(i, {"segment": s, "cell": "cluttered"}) for i, s in _CLUTTERED_ID.items()]
    for env_id, kwargs in ids:
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=env_id,
            entry_point="cfrs.envs.cell_env:TextileCellEnv",
            max_episode_steps=MAX_EPISODE_STEPS,
            kwargs=kwargs,
        )


register_envs()

__all__ = ["ENV_IDS", "MAX_EPISODE_STEPS", "register_envs"]
