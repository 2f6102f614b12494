"""Checkpoints that load without executing code from the file: NumPy arrays and JSON only.

SB3's ``model.save`` zip holds cloudpickled objects (schedules, spaces, the noise), and
``BaseAlgorithm.load`` unpickles them, which runs whatever code the file names. Here a
checkpoint is one ``.npz`` archive (a zip of ``.npy`` arrays, written by `numpy.savez`):

* every tensor of the policy's ``state_dict`` (actor, critic and both targets) and of each
  optimizer's ``state_dict`` (Adam moments and step counts), plus SAC's entropy coefficient,
  as plain numeric arrays named ``t0``, ``t1``, ...;
* ``__state__``: a uint8 array holding UTF-8 JSON with the structure that puts those arrays
  back in place (optimizer hyper-parameters, counters such as ``num_timesteps``) and the
  caller's metadata (e.g. the run's config).

It is read with ``numpy.load(allow_pickle=False)``, which refuses object arrays, so no
unpickling can happen; the model itself is rebuilt from the config (`make_agent`) and the
arrays are copied into it. The replay buffer is saved the same way (`save_replay`), as the
filled part of each array. Both writers go through a temporary file and ``os.replace``, so a
kill at any moment leaves either the previous file or the complete new one.

An SBX (JAX) model is stored in the same file format with ``"library": "sbx"`` in the JSON:
the leaves of its flax train states and its PRNG keys as arrays, each listed under its tree
path (`cfrs.agents.jax_checkpoints`), plus the same counters. The three functions below
tell the two kinds of model apart themselves, so callers need not, and a checkpoint of one
library is refused by a model of the other. SBX uses SB3's replay buffers, so `save_replay`
and `load_replay` serve both.
"""

from __future__ import annotations

import json
import sys
import tokenize
import zipfile
import zlib
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch as th
from stable_baselines3.common.buffers import DictReplayBuffer, ReplayBuffer
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from cfrs.atomic import atomic_open
from cfrs.configuration import UsageError

FORMAT = "cfrs-checkpoint-v1"
"""Format tag written into every checkpoint."""
SB3, SBX = "sb3", "sbx"
"""The ``library`` recorded in a checkpoint (files without one are SB3's)."""
REPLAY_FORMAT = "cfrs-replay-v1"
_STATE_KEY = "__state__"


class CheckpointError(UsageError):
    """A file that is not a (compatible) checkpoint: missing, truncated, damaged, of another
    format, or of another model. The message names the file, in one line."""


_UNREADABLE = (
    OSError,
    ValueError,
    EOFError,
    zipfile.BadZipFile,
    zlib.error,
    NotImplementedError,  # a damaged zip header naming an unknown compression method
    SyntaxError,  # a damaged .npy header (numpy parses it as a Python literal)
    tokenize.TokenError,
    KeyError,
)
"""What reading a damaged .npz can raise (zipfile, zlib and numpy's .npy header parser)."""
_COUNTERS = ("num_timesteps", "n_updates", "episode_num")
_RECORD_FIELDS = {SB3: ("policy", "optimizers", "extra"), SBX: ("trees",)}
"""Fields of a checkpoint's JSON record besides format, algorithm and the counters."""


class Checkpoint(NamedTuple):
    state: dict[str, Any]
    """The decoded JSON: format, counters, structure, ``meta``."""
    arrays: dict[str, np.ndarray]
    """The numeric arrays the structure refers to."""
    path: Path | None = None
    """The file it was read from (for error messages)."""

    @property
    def library(self) -> str:
        return self.state.get("library", SB3)

    @property
    def meta(self) -> dict[str, Any]:
        return self.state.get("meta", {})

    @property
    def num_timesteps(self) -> int:
        return int(self.state["num_timesteps"])


# ---- tree <-> JSON + arrays ---------------------------------------------------------------


def _encode(obj: Any, arrays: dict[str, np.ndarray]) -> Any:
    if isinstance(obj, th.Tensor):
        key = f"t{len(arrays)}"
        arrays[key] = obj.detach().cpu().numpy()
        return {"__tensor__": key}
    if isinstance(obj, np.ndarray):
        key = f"t{len(arrays)}"
        arrays[key] = obj
        return {"__ndarray__": key}
    if isinstance(obj, dict):
        for k in obj:
            if not isinstance(k, str | int) or isinstance(k, bool):
                raise TypeError(f"checkpoint dict keys must be str or int, got {k!r}")
        return {"__dict__": [[k, _encode(v, arrays)] for k, v in obj.items()]}
    if isinstance(obj, tuple):
        return {"__tuple__": [_encode(v, arrays) for v in obj]}
    if isinstance(obj, list):
        return [_encode(v, arrays) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if obj is None or isinstance(obj, bool | int | float | str):
        return obj
    raise TypeError(f"cannot store {type(obj).__name__} in a checkpoint")


def _decode(obj: Any, arrays: dict[str, np.ndarray]) -> Any:
    if isinstance(obj, list):
        return [_decode(v, arrays) for v in obj]
    if isinstance(obj, dict):
        if "__tensor__" in obj:
            return th.from_numpy(np.array(arrays[obj["__tensor__"]]))
        if "__ndarray__" in obj:
            return np.array(arrays[obj["__ndarray__"]])
        if "__tuple__" in obj:
            return tuple(_decode(v, arrays) for v in obj["__tuple__"])
        if "__dict__" in obj:
            return {k: _decode(v, arrays) for k, v in obj["__dict__"]}
        raise CheckpointError(f"unknown checkpoint node {sorted(obj)}")
    return obj


def _write_npz(path: Path, arrays: dict[str, np.ndarray], state: dict[str, Any]) -> None:
    """np.savez through a temporary file beside `path` (fsync, rename over `path`)."""
    blob = np.frombuffer(json.dumps(state).encode("utf-8"), dtype=np.uint8)
    with atomic_open(path, "wb") as fh:
        np.savez(fh, **arrays, **{_STATE_KEY: blob})


def _read_npz(path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The JSON record and the arrays of `path`; any damage is a one-line CheckpointError."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except _UNREADABLE as exc:
        what = " ".join(str(exc).split()) or type(exc).__name__
        raise CheckpointError(f"{path}: not a readable checkpoint (damaged?): {what}") from None
    if _STATE_KEY not in arrays:
        raise CheckpointError(f"{path}: no {_STATE_KEY} record; not a cfrs checkpoint")
    try:
        state = json.loads(arrays.pop(_STATE_KEY).tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{path}: its {_STATE_KEY} record is not JSON: {exc}") from None
    if not isinstance(state, dict):
        raise CheckpointError(f"{path}: its {_STATE_KEY} record is not a JSON object")
    return state, arrays


# ---- model ----------------------------------------------------------------------------------


def _optimizers(model: OffPolicyAlgorithm) -> dict[str, th.optim.Optimizer]:
    out = {"actor": model.policy.actor.optimizer, "critic": model.policy.critic.optimizer}
    ent = getattr(model, "ent_coef_optimizer", None)
    if ent is not None:
        out["ent_coef"] = ent
    return out


def library_of(model: OffPolicyAlgorithm) -> str:
    """The model's library: sbx or sb3 (sbx is not imported: no sbx loaded, no SBX model)."""
    jax_base = sys.modules.get("sbx.common.off_policy_algorithm")
    if jax_base is not None and isinstance(model, jax_base.OffPolicyAlgorithmJax):
        return SBX
    return SB3


def _counters(model: OffPolicyAlgorithm) -> dict[str, int]:
    return {
        "num_timesteps": int(model.num_timesteps),
        "n_updates": int(getattr(model, "_n_updates", 0)),
        "episode_num": int(model._episode_num),
    }


def _restore_counters(model: OffPolicyAlgorithm, state: dict[str, Any]) -> None:
    model.num_timesteps = state["num_timesteps"]
    model._n_updates = state["n_updates"]
    model._episode_num = state["episode_num"]


def save_checkpoint(model: OffPolicyAlgorithm, path: str | Path, meta: dict | None = None) -> None:
    """Write the model's weights, optimizer states and counters to `path` (.npz, atomic)."""
    if library_of(model) == SBX:
        _save_sbx(model, Path(path), meta)
        return
    arrays: dict[str, np.ndarray] = {}
    extra: dict[str, Any] = {}
    if getattr(model, "log_ent_coef", None) is not None:
        extra["log_ent_coef"] = model.log_ent_coef
    state = {
        "format": FORMAT,
        "library": SB3,
        "algorithm": type(model).__name__,
        **_counters(model),
        "policy": _encode(model.policy.state_dict(), arrays),
        "optimizers": {k: _encode(o.state_dict(), arrays) for k, o in _optimizers(model).items()},
        "extra": _encode(extra, arrays),
        "meta": meta or {},
    }
    _write_npz(Path(path), arrays, state)


def read_checkpoint(path: str | Path) -> Checkpoint:
    """The checkpoint at `path`, read without unpickling anything. Its format, step counter
    and metadata are checked here (readers of the step or the run's config need no more);
    `restore_checkpoint` checks the rest of the record."""
    state, arrays = _read_npz(Path(path))
    if state.get("format") != FORMAT:
        raise CheckpointError(f"{path}: format {state.get('format')!r}, expected {FORMAT!r}")
    _check_record(Path(path), state, ("num_timesteps",))
    if not isinstance(state.get("meta", {}), dict):
        raise CheckpointError(f"{path}: malformed record: meta is not an object")
    return Checkpoint(state, arrays, Path(path))


def _check_record(source: Path | str, state: dict[str, Any], fields: tuple[str, ...]) -> None:
    """`fields` are in the record, and its counters among them are integers."""
    missing = [k for k in fields if k not in state]
    if missing:
        raise CheckpointError(f"{source}: malformed record: no {', '.join(missing)}")
    bad = [
        f"{k} = {state[k]!r}"
        for k in fields
        if (k in _COUNTERS and (isinstance(state[k], bool) or not isinstance(state[k], int)))
        or (k == "algorithm" and not isinstance(state[k], str))
    ]
    if bad:
        raise CheckpointError(f"{source}: malformed record: {', '.join(bad)}")


def _source(checkpoint: Checkpoint) -> str:
    return str(checkpoint.path) if checkpoint.path is not None else "checkpoint"


def restore_checkpoint(model: OffPolicyAlgorithm, checkpoint: Checkpoint) -> None:
    """Copy weights, optimizer states and counters of `checkpoint` into `model` (same config)."""
    state, arrays = checkpoint.state, checkpoint.arrays
    library = library_of(model)
    if checkpoint.library not in _RECORD_FIELDS:
        raise CheckpointError(f"{_source(checkpoint)}: unknown library {checkpoint.library!r}")
    fields = ("algorithm", *_COUNTERS, *_RECORD_FIELDS[checkpoint.library])
    _check_record(_source(checkpoint), state, fields)
    if checkpoint.library != library:
        raise CheckpointError(
            f"{_source(checkpoint)}: holds a {checkpoint.library} {state['algorithm']} model; "
            f"it cannot be restored into a {library} model (build it with "
            f"library={checkpoint.library!r})"
        )
    if state["algorithm"] != type(model).__name__:
        raise CheckpointError(
            f"{_source(checkpoint)}: holds a {state['algorithm']} model, "
            f"not a {type(model).__name__}"
        )
    if library == SBX:
        _restore_sbx(model, checkpoint)
        return
    source = _source(checkpoint)
    optimizers = _optimizers(model)
    try:
        policy = _decode(state["policy"], arrays)
        saved = {k: _decode(v, arrays) for k, v in dict(state["optimizers"]).items()}
        extra = _decode(state["extra"], arrays)
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise CheckpointError(f"{source}: damaged record: {exc!r}") from None
    if set(saved) != set(optimizers):
        raise CheckpointError(
            f"{source}: optimizers {sorted(saved)}, this model has {sorted(optimizers)}"
        )
    try:
        model.policy.load_state_dict(policy)
        for name, optimizer in optimizers.items():
            optimizer.load_state_dict(saved[name])
        if "log_ent_coef" in extra:
            with th.no_grad():
                model.log_ent_coef.copy_(extra["log_ent_coef"].to(model.log_ent_coef.device))
    except (RuntimeError, ValueError, KeyError, TypeError) as exc:
        raise CheckpointError(
            f"{source}: does not fit this {type(model).__name__} model (built from another "
            f"config, e.g. net_arch?): {_first_problem(exc)}"
        ) from None
    _restore_counters(model, state)


def _first_problem(exc: BaseException) -> str:
    """One line of a (multi-line) torch load error: its first 'size mismatch' or key line."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    detail = [ln for ln in lines[1:] if not ln.startswith("Error(s)")]
    shown = (detail or lines or [type(exc).__name__])[0]
    more = f" (and {len(detail) - 1} more)" if len(detail) > 1 else ""
    return shown.rstrip(".") + more


# ---- SBX model --------------------------------------------------------------------------------


def _save_sbx(model: OffPolicyAlgorithm, path: Path, meta: dict | None) -> None:
    from cfrs.agents.jax_checkpoints import model_leaves

    arrays: dict[str, np.ndarray] = {}
    trees: dict[str, list[list[str]]] = {}
    for name, leaves in model_leaves(model).items():
        trees[name] = []
        for leaf_path, array in leaves:
            key = f"t{len(arrays)}"
            arrays[key] = array
            trees[name].append([leaf_path, key])
    state = {
        "format": FORMAT,
        "library": SBX,
        "algorithm": type(model).__name__,
        **_counters(model),
        "reset_idx": int(getattr(model, "reset_idx", 0)),
        "trees": trees,
        "meta": meta or {},
    }
    _write_npz(path, arrays, state)


def _restore_sbx(model: OffPolicyAlgorithm, checkpoint: Checkpoint) -> None:
    from cfrs.agents.jax_checkpoints import leaf_mismatches, load_leaves

    state, arrays = checkpoint.state, checkpoint.arrays
    try:
        saved = {
            name: [(leaf_path, arrays[key]) for leaf_path, key in leaves]
            for name, leaves in state["trees"].items()
        }
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{_source(checkpoint)}: damaged tree record: {exc!r}") from None
    problems = leaf_mismatches(model, saved)
    if problems:
        more = f"; and {len(problems) - 4} more" if len(problems) > 4 else ""
        shown = "; ".join(problems[:4]) + more
        raise CheckpointError(
            f"{_source(checkpoint)}: does not fit this {type(model).__name__} model (built "
            f"from another config, e.g. net_arch?): {shown}"
        )
    load_leaves(model, saved)
    _restore_counters(model, state)
    model.reset_idx = state.get("reset_idx", 0)


# ---- replay buffer -----------------------------------------------------------------------------


def _buffer_fields(buffer: ReplayBuffer) -> dict[str, np.ndarray]:
    fields: dict[str, np.ndarray] = {}
    for name in ("observations", "next_observations"):
        value = getattr(buffer, name, None)
        if value is None:  # optimize_memory_usage keeps no next_observations
            continue
        if isinstance(value, dict):
            fields.update({f"{name}/{k}": v for k, v in value.items()})
        else:
            fields[name] = value
    for name in ("actions", "rewards", "dones", "timeouts"):
        fields[name] = getattr(buffer, name)
    return fields


def save_replay(buffer: ReplayBuffer, path: str | Path, meta: dict | None = None) -> None:
    """The filled part of `buffer` as .npz arrays (atomic)."""
    size = buffer.buffer_size if buffer.full else buffer.pos
    fields = _buffer_fields(buffer)
    names = sorted(fields)
    arrays = {f"b{i}": fields[name][:size] for i, name in enumerate(names)}
    state = {
        "format": REPLAY_FORMAT,
        "fields": names,
        "pos": int(buffer.pos),
        "full": bool(buffer.full),
        "buffer_size": int(buffer.buffer_size),
        "n_envs": int(buffer.n_envs),
        "dict": isinstance(buffer, DictReplayBuffer),
        "meta": meta or {},
    }
    _write_npz(Path(path), arrays, state)


def load_replay(buffer: ReplayBuffer, path: str | Path) -> dict[str, Any]:
    """Fill `buffer` (same capacity and spaces) from `path`; returns the file's state record."""
    state, arrays = _read_npz(Path(path))
    if state.get("format") != REPLAY_FORMAT:
        raise CheckpointError(f"{path}: format {state.get('format')!r}, not {REPLAY_FORMAT!r}")
    missing = [k for k in ("fields", "pos", "full", "buffer_size", "n_envs") if k not in state]
    missing += [f"array b{i}" for i in range(len(state.get("fields", ()))) if f"b{i}" not in arrays]
    if missing:
        raise CheckpointError(f"{path}: malformed replay record: no {', '.join(missing)}")
    if (state["buffer_size"], state["n_envs"]) != (buffer.buffer_size, buffer.n_envs):
        raise CheckpointError(
            f"{path}: buffer of {state['buffer_size']} x {state['n_envs']} envs does not fit "
            f"one of {buffer.buffer_size} x {buffer.n_envs}"
        )
    fields = _buffer_fields(buffer)
    if sorted(fields) != state["fields"]:
        raise CheckpointError(f"{path}: fields {state['fields']} != {sorted(fields)}")
    for i, name in enumerate(state["fields"]):
        data, target = arrays[f"b{i}"], fields[name]
        if data.shape[1:] != target.shape[1:] or data.dtype != target.dtype:
            raise CheckpointError(
                f"{path}: {name} is {data.dtype}{data.shape[1:]}, expected "
                f"{target.dtype}{target.shape[1:]}"
            )
        target[: len(data)] = data
    buffer.pos = state["pos"]
    buffer.full = state["full"]
    return state


# ---- other records ----------------------------------------------------------------------------


def save_record(path: str | Path, fmt: str, tree: dict[str, Any], meta: dict | None = None) -> None:
    """A tree of tensors, arrays and JSON values (e.g. a torch module's and its optimizer's
    ``state_dict``) in the checkpoint file format, tagged `fmt` (atomic). For what is not an
    SB3 or SBX model: the distilled student and its DAgger buffer (`cfrs.distillation.distill`)."""
    arrays: dict[str, np.ndarray] = {}
    state = {"format": fmt, "tree": _encode(tree, arrays), "meta": meta or {}}
    _write_npz(Path(path), arrays, state)


def read_record(path: str | Path, fmt: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """(tree, meta) of a `save_record` file of format `fmt`, read without unpickling; any
    damage, or another format, is a one-line `CheckpointError`."""
    state, arrays = _read_npz(Path(path))
    if state.get("format") != fmt:
        raise CheckpointError(f"{path}: format {state.get('format')!r}, expected {fmt!r}")
    if "tree" not in state or not isinstance(state.get("meta", {}), dict):
        raise CheckpointError(f"{path}: malformed record: no tree or meta")
    try:
        tree = _decode(state["tree"], arrays)
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{path}: damaged record: {exc!r}") from None
    return tree, state.get("meta", {})
