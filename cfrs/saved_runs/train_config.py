"""`TrainConfig`, the config of a `cfrs train` run, and what follows from it alone.

Its own module so that the CLI (``--help``), `cfrs eval` and `cfrs protocol` can read a run's
config without importing the training loop; every run folder's config.toml is one of these.

Seeds: training resets draw layouts from the env's generator seeded with ``seed + rank``
(``seed`` < 10 000 000); periodic evaluations use seeds 20 000 000 + k, the final evaluation
10 000 000 + k, so neither shares a seed with training.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from cfrs.configuration import ConfigError, from_dict, load_toml, non_finite_fields

EVAL_SEED_BASE = 10_000_000
"""Final evaluation episode k uses seed EVAL_SEED_BASE + k (training seeds stay below)."""
VALIDATION_SEED_BASE = 20_000_000
"""Periodic evaluation episode k uses seed VALIDATION_SEED_BASE + k."""
ASYMMETRIC_CRITIC = "asymcritic"
"""The learning aid of ``asymmetric = true`` (a critic on the privileged state), as run folders
and evaluation results name it: one token, like the others, so it can stand in a folder name."""
PLANNED_ROUTE = "plannedroute"
"""The learning aid of a phase-goal route planned around the movable obstacles."""
FINE_TUNED_STUDENT = "ftstudent"
"""The learning aid of a learner whose actor starts as a distilled student (`init_student`)."""
STAGES = ("reach", "transfer", "return")
"""The full task's stages in order (`cfrs.envs.tasks.STAGES`, without importing MuJoCo)."""


@dataclass(frozen=True)
class TrainConfig:
    """Train an agent on a textile-cell env (Zhao et al. 2024, Algorithm 1 / Table 5)."""

    env_id: str = "cfrs/TextileReach-v0"
    """Gymnasium id: cfrs/TextileReach-v0, cfrs/TextileTransfer-v0, cfrs/TextileReturn-v0
    or cfrs/TextileFull-v0."""
    reward: Literal["urs", "ufrs", "cfrs"] = "cfrs"
    """Reward system: urs (Eq. 2), ufrs (one rule base) or cfrs (the cascade)."""
    obs_mode: Literal["state", "rgbd"] = "state"
    """state: the 63-dim hand-crafted state (MLP); rgbd: three RGB-D cameras + joints (CNN)."""
    algorithm: Literal["ddpg", "td3", "sac", "crossq"] = "ddpg"
    """Learner: ddpg (the paper's), td3, sac, or crossq (SBX's CrossQ: SAC without target
    networks, batch-renormalised critics; library sbx)."""
    library: Literal["sb3", "sbx"] = "sb3"
    """sb3 (Stable-Baselines3, PyTorch; every feature) or sbx (Stable-Baselines-Jax: the same
    algorithms 1.4x (TD3) to 1.9x (SAC) faster per second on a CPU; state observations, no
    demonstrations)."""
    total_steps: int = 400_000
    """Env steps (agent decisions) to train for; the paper trains 400 k iterations."""
    seed: int = 1
    """Seed of networks, exploration and training layouts (0 <= seed < 10 000 000)."""
    n_envs: int = 1
    """Parallel training envs; > 1 runs them in subprocesses (SubprocVecEnv, forkserver)."""
    n_obstacles: int = 3
    """Boxes on the table (the paper uses 3-7)."""
    cell: Literal["paper", "cluttered"] | None = None
    """The work cell: paper (boxes below every path) or cluttered (stacks in the way,
    `cfrs.envs.clutter`); unset: the env id's own (cfrs/Cluttered*-v0 ids are cluttered)."""
    obstacles: Literal["nearest", "all"] = "nearest"
    """What the state observation holds of the obstacles: nearest (d_min and its direction,
    the paper's localized state) or all (every obstacle as a padded, masked set)."""
    planned_route: bool = False
    """Plan the phase-goal route around the movable obstacles (a learning aid, named
    _plannedroute): the default route knows only A, the fixtures, B and C."""
    reward_route: Literal["straight", "geodesic", "arm_geodesic"] = "straight"
    """How the reward measures the way to the active phase goal: straight, or (geodesic)
    round the movable obstacles, from what the simulator knows, or (arm_geodesic) round them
    where the whole arm can go; the policy never reads it (named _rwgeo / _rwarmgeo; not a
    learning aid)."""
    image_size: int = 64
    """Camera width = height in pixels for obs_mode rgbd (the Kinect's 640 x 480 is too big)."""
    renderer: Literal["egl", "raycast"] = "egl"
    """rgbd renderer: egl (RGB + depth, OpenGL) or raycast (depth only, no OpenGL)."""
    max_episode_steps: int | None = None
    """Time limit per episode; None keeps the registry's 2000 (Table 5)."""
    device: str = "auto"
    """Torch device: auto (CUDA where present), cpu, cuda, cuda:1, ..."""
    torch_threads: int = 1
    """Torch CPU threads (0: torch's default). One is fastest for these small batches on a
    shared CPU: measured 100 vs 6 env steps/s with two threads on a loaded 2-core machine."""
    learning_rate: float = 0.003
    """Adam learning rate of actor and critic (Table 5: 0.003)."""
    gamma: float = 0.99
    """Discount factor (Table 5)."""
    tau: float = 0.005
    """Soft target-update factor (Table 5)."""
    batch_size: int = 64
    """Mini-batch size (Table 5)."""
    buffer_size: int | None = None
    """Replay capacity in transitions; None: min(1e6, buffer_ram_fraction of free RAM)."""
    buffer_ram_fraction: float = 0.5
    """Largest fraction of the available RAM an automatic replay buffer may take."""
    learning_starts: int = 1000
    """Env steps of uniformly random actions before learning starts."""
    ou_theta: float = 0.2
    """OU noise mean-reversion rate (Table 5: theta = 0.2, mu = 0)."""
    ou_sigma: float = 0.2
    """OU noise diffusion per unit of the normalised action."""
    noise: Literal["ou", "gaussian"] = "ou"
    """Exploration noise of ddpg/td3: ou (Table 5) or gaussian (independent per step, the
    TD3 paper's), both scaled by the epsilon decay."""
    gaussian_sigma: float = 0.1
    """Standard deviation of the gaussian noise per unit of the normalised action."""
    epsilon: float = 0.9
    """Exploring factor (Table 5): the noise scale is epsilon ** (step / epsilon_decay_steps)."""
    epsilon_decay_steps: int = 40_000
    """Env steps per factor of epsilon in the noise-scale decay (1.0 at step 0)."""
    net_arch: tuple[int, ...] = (400, 300)
    """Hidden layer sizes of actor and critic."""
    features_dim: int = 256
    """Output size of the rgbd feature extractor."""
    checkpoint_every: int = 10_000
    """Env steps between checkpoints (0: none); the last two are kept."""
    save_replay_buffer: bool = True
    """Store the replay buffer with each checkpoint (rgbd buffers take GBs)."""
    eval_every: int = 20_000
    """Env steps between periodic evaluations on held-out seeds (0: none)."""
    eval_episodes: int = 5
    """Episodes per periodic evaluation (deterministic policy)."""
    final_eval_episodes: int = 100
    """Episodes of the final evaluation written to eval.json (0: skip)."""
    final_video: bool = False
    """After the final evaluation, film its first successful episode (or its first episode,
    if none succeeded) into videos/ of the run folder (`cfrs eval --video`)."""
    explain: bool = False
    """Print a newcomer's reading of the results and what to run next (`make demo`)."""
    keep_best: bool = False
    """Model selection: model.zip is the periodic-evaluation model with the best success
    rate minus collision rate (equal rates ranked by the mean validation return, the latest
    among full ties), saved as best.npz when it is
    evaluated; the last model is kept as model_last.zip. Validation seeds (20 000 000 + k)
    are disjoint from the final evaluation's, so eval.json stays a held-out estimate.
    Guards against TD3's late collapses (benchmarks/RESULTS.md)."""
    action_mode: Literal["joint", "tcp", "tcp_task", "tcp_leg"] = "joint"
    """joint: the paper's six joint-target deltas (up to 0.05 rad a step); tcp: a TCP twist
    (up to 2 cm and 0.05 rad a step) turned into joint deltas by the env's Jacobian;
    tcp_task: a TCP step (up to 2 cm) and a tool tilt about the goal orientation bounded by
    2.3 deg (the env holds the orientation the task needs); tcp_leg: tcp_task
    with the step, the route vectors and nearest_dir in the active leg's frame, so one action
    means "forward along the leg" on every leg (benchmarks/RESULTS.md)."""
    leg_frame_stages: tuple[str, ...] = ()
    """With action_mode tcp_task: the stages (reach, transfer, return) whose TCP step is in
    the active leg's frame, as tcp_leg, while the others keep the world frame. For one policy
    on the full task: the transfer learns in the leg's frame, the reach in the world's
    (benchmarks/RESULTS.md)."""
    stage_step_limits: tuple[int, ...] = ()
    """Full task only: time limits of the reach, the transfer and the return, in env steps
    (e.g. [200, 300, 200], the segments' own limits). An episode whose stage runs past its
    limit is truncated, so a policy stuck in one stage restarts from A instead of spending
    the rest of max_episode_steps there: more attempts at the leg it has not learned per
    10k steps (benchmarks/RESULTS.md). Applies to its evaluations too."""
    phase_goals: bool = False
    """Give each segment a route of phase goals (lift-off, via points past the obstacles,
    goal; `cfrs.envs.phase_goals`) with a latched phase and a staged potential. Part of the
    reward, not a learning aid: the policy sees only its latched phase and the vector to the
    active goal, which a controller knows of its own route."""
    align_step_scale: float = 1.0
    """TCP step in the align phase (the last leg, within ~10 cm of the goal) as a fraction of
    the full step (tcp and tcp_task actions): a finer step there lets a deterministic policy
    settle inside the 10 mm success radius (benchmarks/RESULTS.md)."""
    align_step_clamp: bool = False
    """In the align phase a TCP step never passes the goal (tcp_task and tcp_leg actions):
    it is shortened, direction kept, to end on the goal at the farthest
    (`TextileCellEnv._clamp_at_goal`). A choice of action space, not a learning aid."""
    phase_route: Path | None = None
    """A TOML file of your own phase goals per stage (`cfrs.envs.phase_goals.load_routes`);
    unset: the scripted planner's route. Only with phase_goals."""
    scripted_starts: float = 0.0
    """Fraction of training episodes that begin part-way along the scripted path
    (`cfrs.envs.curriculum.ScriptedStarts`); evaluation always starts at A. Privileged: runs
    with it are named _ss and reported apart from the paper-faithful ones."""
    layer_norm: bool = False
    """LayerNorm in the critics' hidden layers (library sbx only): steadier Q targets on the
    long routes of the transfer and the full task."""
    actor_squash_penalty: float = 0.0
    """Weight of a penalty on the actor's pre-tanh output (library sbx, td3/ddpg): keeps
    the deterministic actor out of tanh saturation, where the critic's gradient vanishes
    (`cfrs.agents.squash_penalty`). A learner setting, not a learning aid."""
    actor_temporal_smoothness: float = 0.0
    """Weight of CAPS' temporal term, mean |pi(s) - pi(s')|^2 over consecutive states, in
    the actor loss (library sbx, td3/ddpg, state observations; `cfrs.agents.smoothness`):
    damps the two-step cycle of a deterministic actor beside a goal. A learner setting, not
    a learning aid."""
    actor_hidden_fields: tuple[str, ...] = ()
    """State fields the actor does not read, the critic still does (library sbx, td3/ddpg;
    `cfrs.agents.actor_inputs`). ["phase", "route_phase"]: the actor acts on the last leg
    as it learned to on the others, instead of extrapolating from an input it first meets
    there. A learner setting, not a learning aid."""
    actor_stage_heads: bool = False
    """One actor head (an MLP of its own) per stage, picked by the stage one-hot (library
    sbx, td3/ddpg; `cfrs.agents.actor_inputs`): one policy on the full task in which the
    return's updates no longer undo the reach's actions near A. A learner setting, not a
    learning aid."""
    set_encoder: Literal["none", "deepsets", "attention", "flat"] = "none"
    """Encoder of the obstacle set (obstacles = "all"): deepsets or attention (invariant to the
    obstacles' order), flat (an MLP over the sorted, padded list), all library sb3
    (`cfrs.agents.set_encoder`); deepsets also library sbx (`cfrs.agents.jax_set_encoder`);
    none: the MLP reads the whole state."""
    asymmetric: bool = False
    """Asymmetric actor-critic (obs_mode rgbd, library sb3; ddpg, td3 or sac): the critic
    reads the env's state vector, the actor the cameras, joints and stage as before
    (`cfrs.agents.asymmetric`). The critic is used only in training, so the deployed policy
    still acts on images alone; but it learned from privileged state: a learning aid, named
    asymcritic in the run folder and reported apart."""
    route_features: Literal["none", "vector", "phase"] = "none"
    """What the rgbd learner's extractor reads of the route besides the images (library sb3;
    `cfrs.agents.fine_tune`): none (the paper's end-to-end agent), vector or phase (a
    distilled student's route inputs, with or without the vector to the active goal)."""
    init_student: str | None = None
    """A distilled student (`cfrs distill` run folder or student.npz) whose weights start
    the actor and the critics' image encoders (obs_mode rgbd, library sb3, td3 or ddpg;
    features_dim, net_arch, route_features and image_size its own): RL fine-tuning of the
    student, issue 29. The student learned from a privileged teacher: a learning aid, named
    ftstudent in the run folder and reported apart."""
    critic_warmup_steps: int = 0
    """Gradient steps at the start in which only the critics learn (sb3 td3/ddpg): a loaded
    student is not undone by a critic that knows nothing yet."""
    warmup_actions: Literal["random", "policy"] = "random"
    """What acts in the first learning_starts steps (sb3 td3/ddpg): uniform random actions,
    or the policy with its exploration noise (a loaded student fills the buffer)."""
    student_bc_weight: float = 0.0
    """With init_student: weight of a cloning term towards the student's own actions on the
    replay states, beside the normalised Q term (TD3+BC's actor loss;
    `cfrs.agents.fine_tune.StudentAnchor`): the actor improves on the student only as far
    as its critic says it pays. 0: off (the plain TD3 actor loss)."""
    student_bc_decay_steps: int = 0
    """Env steps over which student_bc_weight falls linearly to 0 (0: constant)."""
    train_freq: int = 1
    """Env steps (of every env) between two rounds of gradient steps; 1: after every step,
    as the paper's Algorithm 1."""
    gradient_steps: int = -1
    """Gradient steps per round; -1: one per transition collected in it (train_freq * n_envs,
    Algorithm 1's ratio of one). Fewer trade samples for wall-clock; with library sbx a
    round runs in one jitted call (benchmarks/RESULTS.md, time to a working planner)."""
    n_steps: int = 1
    """n-step TD targets (SB3's NStepReplayBuffer), state observations only; 1 is the paper's
    one-step DDPG target. Longer targets carry the success bonus back along a ~46-step path
    in fewer updates."""
    demo_episodes: int = 0
    """Scripted demonstration episodes (ddpg/td3, joint actions): put in the replay buffer,
    and the actor gets a behaviour-cloning term (`cfrs.agents.demonstrations`,
    DDPGfD-style). Privileged: runs with it are named _demo{N} and reported apart."""
    demo_bc_weight: float = 1.0
    """Weight of the cloning term against the normalised Q term (only with demo_episodes)."""
    demo_bc_decay_steps: int = 0
    """Env steps over which the cloning weight falls linearly to 0 (0: constant). After it the
    actor learns from its reward alone: what it keeps of the demonstrations it keeps for
    that reward."""
    demo_noise: float = 0.3
    """Std of the Gaussian noise added to the demonstrator's executed actions (normalised
    units); the labels stay clean, so the demonstrations show how to get back onto the path
    (DART). 0 records clean demonstrations, which an MLP clones badly (see RESULTS.md)."""
    demo_q_filter: bool = False
    """Clone only where the critic rates the demonstrated action above the actor's (Nair et
    al. 2018); off by default: a young critic overrates its actor's actions and the filter
    then drops nearly every demonstration (see `cfrs.agents.demonstrations`)."""
    finisher: Literal["none", "servo"] = "none"
    """servo: a Jacobian servo takes over within 50 mm / 10 deg of the goal (privileged state;
    a different method, reported separately); none: the policy alone (the paper's)."""
    out: Path = Path("runs")
    """Folder that receives the run folder."""
    exp_name: str | None = None
    """Experiment name in the run folder; None: {algorithm}_{reward}_{obs_mode}[_servo]."""
    resume: Path | None = None
    """Run folder to continue from its last checkpoint (its config.toml is used; of the
    other flags only those in RESUME_CHANGES, e.g. total_steps, may change)."""
    progress_bar: bool = True
    """Show a tqdm progress bar on stderr."""

    def __post_init__(self) -> None:
        from cfrs.envs import ENV_IDS

        def need(name: str, ok: bool, expected: str) -> None:
            if not ok:
                raise ConfigError(f"{name}: must be {expected}, got {getattr(self, name)!r}")

        for name, choices in (
            ("reward", ("urs", "ufrs", "cfrs")),
            ("obs_mode", ("state", "rgbd")),
            ("algorithm", ("ddpg", "td3", "sac", "crossq")),
            ("renderer", ("egl", "raycast")),
            ("finisher", ("none", "servo")),
            ("action_mode", ("joint", "tcp", "tcp_task", "tcp_leg")),
            ("library", ("sb3", "sbx")),
            ("noise", ("ou", "gaussian")),
            ("route_features", ("none", "vector", "phase")),
            ("warmup_actions", ("random", "policy")),
        ):
            if getattr(self, name) not in choices:
                raise ConfigError(
                    f"{name}: {getattr(self, name)!r} is not one of {', '.join(choices)}"
                )
        if self.env_id not in ENV_IDS:
            raise ConfigError(f"env_id: unknown env {self.env_id!r}; one of {', '.join(ENV_IDS)}")
        for name in non_finite_fields(self):
            need(name, False, "a finite number")
        need("total_steps", self.total_steps >= 1, ">= 1")
        need("seed", 0 <= self.seed < EVAL_SEED_BASE - 1000, "in [0, 9 999 000)")
        need("n_envs", 1 <= self.n_envs <= 256, "in 1..256")
        need("train_freq", self.train_freq >= 1, ">= 1")
        need("gradient_steps", self.gradient_steps == -1 or self.gradient_steps >= 1, "-1 or >= 1")
        need("n_obstacles", 0 <= self.n_obstacles <= 10, "in 0..10")
        need("cell", self.cell in (None, "paper", "cluttered"), "paper, cluttered or unset")
        need(
            "cell",
            not (self.cell == "paper" and self.env_id.startswith("cfrs/Cluttered")),
            f"cluttered or unset with env_id {self.env_id}",
        )
        need("obstacles", self.obstacles in ("nearest", "all"), "nearest or all")
        need(
            "set_encoder",
            self.set_encoder in ("none", "deepsets", "attention", "flat"),
            "one of none, deepsets, attention, flat",
        )
        need(
            "set_encoder",
            self.set_encoder == "none"
            or (
                self.obstacles == "all"
                and (self.library == "sb3" or self.set_encoder == "deepsets")
            ),
            "none unless obstacles is all (it encodes the obstacle set), and deepsets with "
            "library sbx (attention and flat are torch, library sb3)",
        )
        need(
            "obstacles",
            self.obstacles == "nearest" or self.obs_mode == "state",
            "nearest with obs_mode rgbd (an image observation never holds obstacle poses)",
        )
        need(
            "planned_route", not self.planned_route or self.phase_goals, "false without phase_goals"
        )
        need(
            "reward_route",
            self.reward_route in ("straight", "geodesic", "arm_geodesic"),
            "one of straight, geodesic, arm_geodesic",
        )
        need(
            "reward_route",
            self.reward_route == "straight" or self.phase_goals,
            "straight unless phase_goals is true (it measures the legs of phase goals)",
        )
        need("image_size", 8 <= self.image_size <= 4096, "in 8..4096")
        need(
            "max_episode_steps",
            self.max_episode_steps is None or self.max_episode_steps >= 1,
            ">= 1 or unset",
        )
        need("torch_threads", self.torch_threads >= 0, ">= 0")
        need("learning_rate", self.learning_rate > 0, "> 0")
        need("gamma", 0 < self.gamma <= 1, "in (0, 1]")
        need("tau", 0 < self.tau <= 1, "in (0, 1]")
        need("batch_size", self.batch_size >= 1, ">= 1")
        need("buffer_size", self.buffer_size is None or self.buffer_size >= 1, ">= 1 or unset")
        need("buffer_ram_fraction", 0 < self.buffer_ram_fraction <= 1, "in (0, 1]")
        need("learning_starts", self.learning_starts >= 0, ">= 0")
        need("ou_theta", self.ou_theta >= 0, ">= 0")
        need("ou_sigma", self.ou_sigma >= 0, ">= 0")
        need("gaussian_sigma", self.gaussian_sigma >= 0, ">= 0")
        need("epsilon", 0 < self.epsilon <= 1, "in (0, 1]")
        need("epsilon_decay_steps", self.epsilon_decay_steps >= 1, ">= 1")
        need("net_arch", len(self.net_arch) > 0 and min(self.net_arch) >= 1, "positive sizes")
        need("features_dim", self.features_dim >= 1, ">= 1")
        need("checkpoint_every", self.checkpoint_every >= 0, ">= 0")
        need("eval_every", self.eval_every >= 0, ">= 0")
        need("eval_episodes", self.eval_episodes >= 0, ">= 0")
        need("final_eval_episodes", self.final_eval_episodes >= 0, ">= 0")
        need("align_step_scale", 0 < self.align_step_scale <= 1, "in (0, 1]")
        if self.align_step_clamp and self.action_mode not in ("tcp_task", "tcp_leg"):
            raise ConfigError(
                "align_step_clamp: shortens a TCP step, so action_mode must be 'tcp_task' or "
                f"'tcp_leg', got {self.action_mode!r}"
            )
        need("scripted_starts", 0.0 <= self.scripted_starts <= 1.0, "in [0, 1]")
        need("leg_frame_stages", set(self.leg_frame_stages) <= set(STAGES), f"among {STAGES}")
        if self.leg_frame_stages and self.action_mode != "tcp_task":
            raise ConfigError(
                "leg_frame_stages: the named stages step in tcp_leg's frame and the others in "
                f"tcp_task's, so action_mode must be 'tcp_task', got {self.action_mode!r}"
            )
        if self.stage_step_limits:
            need(
                "stage_step_limits",
                self.env_id == "cfrs/TextileFull-v0",
                "unset on a segment (it has max_episode_steps); set on cfrs/TextileFull-v0",
            )
            need(
                "stage_step_limits",
                len(self.stage_step_limits) == 3 and min(self.stage_step_limits) >= 1,
                "three positive step counts (reach, transfer, return)",
            )
        need("n_steps", self.n_steps >= 1, ">= 1")
        if self.n_steps > 1 and self.obs_mode == "rgbd":
            raise ConfigError(
                "n_steps: n-step returns need obs_mode 'state' (SB3 has no n-step buffer for "
                "the rgbd Dict observations)"
            )
        need("demo_episodes", self.demo_episodes >= 0, ">= 0")
        need("demo_bc_weight", self.demo_bc_weight >= 0, ">= 0")
        need("demo_noise", 0 <= self.demo_noise <= 2, "in [0, 2]")
        need("demo_bc_decay_steps", self.demo_bc_decay_steps >= 0, ">= 0")
        if self.demo_episodes > 0 and self.algorithm in ("sac", "crossq"):
            raise ConfigError(
                f"demo_episodes: demonstrations need algorithm ddpg or td3, not {self.algorithm}"
            )
        if self.algorithm == "crossq" and self.library != "sbx":
            raise ConfigError("algorithm: crossq is SBX's (library sbx); SB3 has none")
        need("critic_warmup_steps", self.critic_warmup_steps >= 0, ">= 0")
        need("student_bc_weight", self.student_bc_weight >= 0, ">= 0")
        need("student_bc_decay_steps", self.student_bc_decay_steps >= 0, ">= 0")
        if self.route_features != "none" and (self.obs_mode != "rgbd" or self.library != "sb3"):
            raise ConfigError(
                "route_features: reads the route beside the images: needs obs_mode 'rgbd' and "
                f"library 'sb3', got {self.obs_mode!r}, {self.library!r}"
            )
        tuning = (  # AgentConfig.fine_tunes, checked before a run folder is made
            self.critic_warmup_steps > 0
            or self.warmup_actions == "policy"
            or self.student_bc_weight > 0
        )
        if (tuning or self.init_student is not None) and (
            self.library != "sb3" or self.algorithm not in ("td3", "ddpg")
        ):
            raise ConfigError(
                "init_student, critic_warmup_steps, warmup_actions, student_bc_weight: need "
                f"library sb3 and algorithm td3 or ddpg, got {self.library} {self.algorithm}"
            )
        if self.init_student is not None:
            if self.obs_mode != "rgbd":
                raise ConfigError("init_student: a student acts on images: needs obs_mode 'rgbd'")
            if not Path(self.init_student).exists():
                raise ConfigError(f"init_student: {self.init_student}: no such file or folder")
        if self.phase_route is not None:
            from cfrs.envs.phase_goals import PhaseGoalError, load_routes

            if not self.phase_goals:
                raise ConfigError("phase_route: set phase_goals = true to use it")
            try:
                load_routes(self.phase_route)
            except PhaseGoalError as exc:
                raise ConfigError(f"phase_route: {exc}") from None
        if self.asymmetric and (self.obs_mode != "rgbd" or self.library != "sb3"):
            raise ConfigError(
                "asymmetric: the state critic of an image actor needs obs_mode 'rgbd' and "
                f"library 'sb3', got obs_mode {self.obs_mode!r}, library {self.library!r}"
            )
        if self.library == "sbx" and (self.obs_mode != "state" or self.demo_episodes > 0):
            raise ConfigError(
                "library: sbx takes state observations and no demonstrations "
                f"(obs_mode {self.obs_mode!r}, demo_episodes {self.demo_episodes}); use sb3"
            )
        if self.actor_temporal_smoothness and (
            self.library != "sbx" or self.algorithm not in ("td3", "ddpg")
        ):
            raise ConfigError(
                "actor_temporal_smoothness: needs library sbx and algorithm td3 or ddpg, got "
                f"{self.library} {self.algorithm}"
            )
        if self.actor_hidden_fields:
            # The field names are checked where the actor is built (before any training
            # step, `cfrs.agents.actor_inputs.kept_indices`): a config stays importable
            # without MuJoCo (`cfrs reproduce --dry-run`).
            if self.library != "sbx" or self.algorithm not in ("td3", "ddpg"):
                raise ConfigError(
                    "actor_hidden_fields: needs library sbx and algorithm td3 or ddpg, got "
                    f"{self.library} {self.algorithm}"
                )
        if self.actor_stage_heads and (
            self.library != "sbx" or self.algorithm not in ("td3", "ddpg")
        ):
            raise ConfigError(
                "actor_stage_heads: needs library sbx and algorithm td3 or ddpg, got "
                f"{self.library} {self.algorithm}"
            )
        if self.demo_episodes > 0 and self.action_mode != "joint":
            raise ConfigError(
                "demo_episodes: demonstrations need action_mode 'joint' (the scripted "
                f"controller commands joint targets), got {self.action_mode!r}"
            )
        if self.exp_name is not None and (
            not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.+-]*", self.exp_name) or "__" in self.exp_name
        ):
            raise ConfigError(
                f"exp_name: {self.exp_name!r} must be letters, digits and _ . + - without '__'"
            )


# ---- config helpers -------------------------------------------------------------------------


def config_dict(config: TrainConfig) -> dict[str, Any]:
    """JSON-able field values (Paths as strings, tuples as lists)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if isinstance(value, Path):
            value = str(value)
        elif isinstance(value, tuple):
            value = list(value)
        out[f.name] = value
    return out


def learning_aids(config: TrainConfig) -> list[str]:
    """The privileged learning aids of a run, as its folder names them; [] is the paper's
    method (pure RL from the policy's own observations). TCP-twist actions are a choice of
    action space (the paper says only "6 motion-space actions"), and phase goals are part of
    the reward: neither is an aid, both are named in the run folder (`default_exp_name`)."""
    aids = []
    if config.scripted_starts > 0:
        aids.append(f"ss{config.scripted_starts:g}")
    if config.demo_episodes > 0:
        aids.append(f"demo{config.demo_episodes}")
    if config.finisher == "servo":
        aids.append("servo")
    if config.asymmetric:
        aids.append(ASYMMETRIC_CRITIC)
    if config.planned_route:
        aids.append(PLANNED_ROUTE)
    if config.init_student is not None:
        aids.append(FINE_TUNED_STUDENT)
    return aids


def run_exp_name(config: TrainConfig) -> str:
    """The experiment name of the run folder: `exp_name` (or `default_exp_name`), with each
    learning aid it does not name appended, so an aided run never reads as pure RL."""
    exp_name = config.exp_name or default_exp_name(config)
    unnamed = [aid for aid in learning_aids(config) if aid not in exp_name.split("_")]
    return "_".join([exp_name, *unnamed])


def default_exp_name(config: TrainConfig) -> str:
    choices = ["pg"] if config.phase_goals else []
    if config.obstacles == "all":
        choices.append("obsall")
    if config.set_encoder != "none":
        choices.append(config.set_encoder)
    if config.reward_route != "straight":
        choices.append({"geodesic": "rwgeo", "arm_geodesic": "rwarmgeo"}[config.reward_route])
    if config.action_mode != "joint":
        choices.append(config.action_mode.replace("_", ""))
    if config.align_step_clamp:
        choices.append("clamp")
    if config.actor_temporal_smoothness > 0:
        choices.append(f"caps{config.actor_temporal_smoothness:g}")
    if config.leg_frame_stages:
        choices.append("leg" + "".join(config.leg_frame_stages))
    if config.stage_step_limits:
        choices.append("sl" + "-".join(map(str, config.stage_step_limits)))
    if config.student_bc_weight > 0:
        decay = f"d{config.student_bc_decay_steps}" if config.student_bc_decay_steps else ""
        choices.append(f"sbc{config.student_bc_weight:g}{decay}")
    if (config.train_freq, config.gradient_steps) != (1, -1):
        updates = "" if config.gradient_steps == -1 else f"gs{config.gradient_steps}"
        choices.append(f"tf{config.train_freq}{updates}")
    return "_".join(
        [f"{config.algorithm}_{config.reward}_{config.obs_mode}", *choices, *learning_aids(config)]
    )


def agent_config(config: TrainConfig, seed: int | None = None, learning_starts: int | None = None):
    """The learner's half of `config` (`cfrs.agents.AgentConfig`): every AgentConfig field
    that `TrainConfig` also has, by name (``policy_kwargs`` is not a file setting)."""
    from cfrs.agents import AgentConfig

    shared = {
        f.name: getattr(config, f.name)
        for f in dataclasses.fields(AgentConfig)
        if f.name != "policy_kwargs"
    }
    if seed is not None:
        shared["seed"] = seed
    if learning_starts is not None:
        shared["learning_starts"] = learning_starts
    return AgentConfig(**shared)


def read_run_config(run_dir: str | Path, cls: type | None = None) -> Any:
    """The config (a `cls`, default TrainConfig; `cfrs distill` passes its DistillConfig)
    stored in a run folder's config.toml."""
    cls = cls or TrainConfig
    path = Path(run_dir) / "config.toml"
    if not path.is_file():
        raise ConfigError(f"resume: {run_dir} is not a run folder (no config.toml)")
    return from_dict(cls, load_toml(cls, path), source=str(path))


RESUME_CHANGES = (
    "total_steps",
    "checkpoint_every",
    "final_eval_episodes",
    "final_video",
    "explain",
    "progress_bar",
    "device",
    "torch_threads",
)
"""Fields a ``--resume`` may change: the length of the run, its checkpoint interval, the final
report, and where it computes. Every other field shapes what is learned (the env, the
learner, the seeds, the periodic evaluations that keep_best compares) and stays the run's."""


def resume_config(run_dir: str | Path, changes: dict[str, Any] | None = None) -> TrainConfig:
    """The run's stored config with `changes` (field -> value, e.g. the flags given with
    ``--resume``) applied where `RESUME_CHANGES` allows; any other change is refused by name.
    (`train` writes the changed config to the run's config.toml, so a later resume keeps it.)"""
    run_dir = Path(run_dir)
    stored = read_run_config(run_dir)
    if stored.buffer_size is None:
        raise ConfigError(f"{run_dir}/config.toml: buffer_size must be resolved")
    changes = dict(changes or {})
    if changes.get("exp_name") is not None:  # compared as the folder names it
        changes["exp_name"] = run_exp_name(
            dataclasses.replace(stored, exp_name=changes["exp_name"])
        )
    return apply_resume_changes(
        stored, changes, RESUME_CHANGES, run_dir, " (start a new run for the others)"
    )


def apply_resume_changes(
    stored: Any, changes: dict[str, Any], allowed: tuple[str, ...], run_dir: Any, hint: str = ""
) -> Any:
    """`stored` (a run's config) with the `changes` that differ from it, each of which must be
    in `allowed`; any other change is refused by name (`cfrs train` and `cfrs distill`)."""
    changed = {k: v for k, v in changes.items() if k != "resume" and v != getattr(stored, k)}
    refused = [k for k in changed if k not in allowed]
    if refused:
        what = "; ".join(
            f"--{k.replace('_', '-')} {changed[k]!r} (the run has {getattr(stored, k)!r})"
            for k in refused
        )
        flags = ", ".join(f"--{k.replace('_', '-')}" for k in allowed)
        raise ConfigError(
            f"resume: {run_dir} cannot change {what}; a resume may change only {flags}{hint}"
        )
    return dataclasses.replace(stored, **changed) if changed else stored
