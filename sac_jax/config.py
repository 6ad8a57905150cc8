"""Configuration: one frozen dataclass for the algorithm, one for a training run.

Every field's docstring is its `--help` text in `train.py`. Derived values come from functions
(see `sac_jax.loop.trainer`), never from mutating a config.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from typing import Literal, NamedTuple

# The allowed values of the config's choices, in one place: the command line (tyro) offers them,
# validation checks a config built in code or read from config.json against them, and the core's
# tables (networks.ACTIVATIONS, agent.OPTIMIZERS, ...) are keyed by them (tests/test_presets.py).
Algorithm = Literal["twin_q", "value"]
Activation = Literal["relu", "selu", "elu", "gelu", "silu", "tanh"]
Init = Literal["fanin", "report", "flax"]
LogStdMode = Literal["clip", "tanh"]
Optimizer = Literal["adam", "amsgrad"]
MatmulPrecision = Literal["highest", "tensorfloat32", "bfloat16", "default"]
ReplaySampling = Literal["uniform", "ere", "per"]
DeviceMode = Literal["data", "seeds"]
Physics = Literal["jax", "warp"]


def choices(kind) -> tuple[str, ...]:
    """The values of one of the Literal types above."""
    return typing.get_args(kind)


def one_of(kind) -> str:
    """'a, b or c': the values of a Literal type, as an error message offers them."""
    values = choices(kind)
    return values[0] if len(values) == 1 else f"{', '.join(values[:-1])} or {values[-1]}"


def unknown_choice(flag: str, value: str, kind) -> str:
    """The one-line refusal of a value outside a Literal type's choices, wherever it is found: by
    validation (a config built in code, or config.json) or by the command line's parser."""
    return f"--{flag} {value!r} is unknown; use {one_of(kind)}"


def choice_flags() -> dict[str, object]:
    """Every command-line flag whose values are one of the Literal types above -> that type."""
    found = {}
    for cls in (TrainConfig, SACConfig):
        for name, hint in typing.get_type_hints(cls).items():
            for kind in (hint, *typing.get_args(hint)):  # X, X | None, tuple[X, ...]
                if typing.get_origin(kind) is Literal:
                    found[name.replace("_", "-")] = kind
    return found


@dataclasses.dataclass(frozen=True)
class SACConfig:
    """Soft Actor-Critic: networks, losses and optimisers."""

    algorithm: Algorithm = "twin_q"
    """'twin_q': SAC with a clipped double-Q target from target critics (the SAC v2 paper, Spinning
    Up today). 'value': the original SAC with a state-value network V and its Polyak target, which
    the report implements (Q targets r + gamma V'(s'), V target min_i Q_i(s, a~) - alpha log pi)."""
    hidden_sizes: tuple[int, ...] = (256, 256)
    """Widths of the hidden layers of the policy and of each critic."""
    activation: Activation = "relu"
    """Hidden-layer activation: relu, selu, elu, gelu, silu or tanh."""
    init: Init = "fanin"
    """Weight initialisation: 'fanin' (uniform +-1/sqrt(fan_in), small uniform last layers; report
    section 3.3), 'report' (the report's code exactly: hidden weights uniform +-1/sqrt(width),
    hidden biases 0.1, last layers uniform +-3e-3 for Q and V and +-1e-3 for the policy) or 'flax'
    (LeCun normal, zero bias; the SNN paper's choice for selu)."""
    critic_layer_norm: bool = False
    """Apply LayerNorm after every hidden layer of the critics."""
    n_critics: int = 2
    """Number of Q networks; the target takes the minimum over all of them."""
    log_std_mode: LogStdMode = "clip"
    """How the policy's log-std is kept in [-20, 2]: 'clip' or 'tanh' (smooth rescaling)."""
    optimizer: Optimizer = "adam"
    """Optimiser for every network: 'adam' or 'amsgrad'."""
    flatten_optimizer: bool = False
    """Run each network's optimiser on one flat vector of all its parameters (optax.flatten): the
    same arithmetic in fewer, larger kernels. Changes the layout of optimiser states in checkpoints."""
    shared_actor_forward: bool = False
    """Twin-Q update: run the policy once on [s; s'] (one batch of 2 x batch_size) for both the
    target's a' ~ pi(.|s') and the actor loss at s, instead of twice: the same arithmetic in fewer,
    larger kernels, at the price of an actor backward pass over both halves (half of it zeros)."""
    actor_lr: float = 3e-4
    """Learning rate of the policy."""
    critic_lr: float = 3e-4
    """Learning rate of the critics."""
    alpha_lr: float = 3e-4
    """Learning rate of log(alpha) when alpha is tuned."""
    discount: float = 0.99
    """Discount factor gamma, in (0, 1]."""
    tau: float = 0.005
    """Polyak coefficient: target <- (1 - tau) * target + tau * online (Spinning Up's polyak = 1 - tau)."""
    batch_size: int = 256
    """Transitions per gradient update."""
    alpha: float = 0.2
    """Entropy coefficient: its fixed value, or its starting value when autotune_alpha is on."""
    autotune_alpha: bool = True
    """Tune alpha toward target_entropy by gradient descent; off keeps alpha fixed."""
    target_entropy: float | None = None
    """Entropy the tuned alpha aims for; default -|A| (minus the number of action dimensions)."""
    policy_l2: float = 0.0
    """Weight of an L2 penalty on the policy's pre-tanh mean and log-std: weight * (mean(mu^2) +
    mean(log_std^2)) (the report's code: 1e-3)."""
    reward_scale: float = 1.0
    """Factor applied to rewards inside the critic target."""
    normalize_observations: bool = False
    """Normalise observations with running mean/std statistics kept in the agent's state."""
    obs_clip: float | None = 10.0
    """With normalize_observations, clip each normalised observation to [-obs_clip, obs_clip]; None
    leaves them unbounded. A dimension that stayed constant through the warm-up (a contact force
    that never fired) has a std near zero, so its first non-zero value would otherwise reach the
    networks scaled by up to 1e6."""
    matmul_precision: MatmulPrecision | None = None
    """Precision of the networks' matmuls in the update and the policy: 'highest' (full float32),
    'tensorfloat32', 'bfloat16' or 'default' (JAX's fastest for float32 on the device: TF32 on
    recent NVIDIA GPUs). None keeps JAX's own setting (JAX_DEFAULT_MATMUL_PRECISION). The
    environments' physics is not affected."""


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """A training run: environment, data collection, evaluation and output."""

    env: str = "ant"
    """Environment name (see `envs.names()`)."""
    physics: Physics = "jax"
    """Physics of the project's MuJoCo tasks: MJX's jax implementation, or warp for the kernels
    of MuJoCo Warp, with the package's warp extra installed (envs/warp_physics.py). The task is
    the same either way, and so play, evaluate and export step a trained run on jax."""
    seed: int = 0
    """Seed of the first agent; agent k uses seed + k."""
    num_seeds: int = 1
    """Independent agents trained together in one compiled program (vmap); with `buffer_sizes` or
    `optimizers`, the seeds of each variant."""
    total_steps: int = 1_000_000
    """Environment steps per agent, summed over its parallel environments."""
    num_envs: int = 1
    """Parallel environments per agent, stepped as one batch inside jit."""
    updates_per_step: int = 1
    """Gradient updates after each batched environment step (one step of all num_envs envs)."""
    start_steps: int = 10_000
    """Environment steps that use uniform random actions before the policy takes over."""
    learning_starts: int = 1_000
    """Transitions collected before the first update (the warm-up)."""
    buffer_size: int = 1_000_000
    """Replay capacity in transitions; the oldest are overwritten once full."""
    buffer_sizes: tuple[int, ...] = ()
    """Replay capacities of variants trained in one program (the report's buffer study): with V
    sizes the run trains V x num_seeds agents, agent v * num_seeds + s keeping only the newest
    buffer_sizes[v] transitions and seeded with seed + s, so that it learns as in a run of its own
    with that buffer_size, up to float rounding. Every agent's arrays take buffer_size rows, which
    must be the largest."""
    optimizers: tuple[Optimizer, ...] = ()
    """Optimizers of variants trained in one program (the report's optimizer study): 'adam' and/or
    'amsgrad', agent v * num_seeds + s using optimizers[v] for its three optimisers and seeded with
    seed + s (see sac_jax/core/optimizers.py); sac.optimizer is then unused. Not with buffer_sizes."""
    variant_specs: tuple[str, ...] = ()
    """Variants trained in one program, each a spec of overrides of this run's settings: 'base' (none),
    or key=value items joined by commas among hidden (the width of every hidden layer, at most the
    run's), buffer_size (at most the run's), optimizer, activation (the run's or selu), init,
    time_feature (on/off) and replay_sampling (uniform, ere or per); e.g. `base hidden=128
    activation=selu,init=flax time_feature=on replay_sampling=per`. Agent
    v * num_seeds + s is variant v seeded with seed + s and computes what that variant trained alone
    computes, up to float rounding (see sac_jax/loop/study.py). Not with buffer_sizes or optimizers."""
    replay_sampling: ReplaySampling = "uniform"
    """How updates sample the replay: 'uniform', 'ere' (emphasise recent experience, see
    sac_jax/core/sampling.py) or 'per' (proportional prioritised replay, see sac_jax/core/priority.py)."""
    ere_eta: float = 0.996
    """ERE's eta at the start of training (annealed to 1); smaller means more recent data."""
    ere_min_window: int = 5000
    """ERE's c_min: the fewest most-recent transitions an update samples from."""
    per_alpha: float = 0.6
    """PER's alpha, in [0, 1]: priorities are (|TD error| + eps)^alpha; 0 is uniform sampling."""
    per_beta: float = 0.4
    """PER's beta at the start of training, in [0, 1], annealed linearly to 1: the importance
    weights (N P(i))^-beta undo the sampling's bias fully at 1."""
    per_eps: float = 1e-6
    """PER's eps, > 0: added to |TD error| so that no transition's priority falls to zero."""
    episode_length: int = 1000
    """Time limit of an episode; reaching it truncates (bootstraps) rather than terminates."""
    time_feature: bool = False
    """Append the remaining fraction of the episode to the observation (report section 5.3)."""
    timeout_terminal: bool = False
    """Store a time-out as a true termination, so its target does not bootstrap. Pardo et al.'s
    time-aware agent: with time_feature the remaining time is part of the state and reaching zero
    ends the episode for good. Without time_feature the time-out is not in the state, so this
    stores targets the agent cannot predict (their "time-unaware" case)."""
    stagger_episode_starts: bool = False
    """Cut each training env's first episode at its own random step (uniform in [0,
    episode_length)), so that envs reset together do not start and end every later episode together
    (see envs.wrappers.with_elapsed_steps). The cut is a time-out, bootstrapped as any other.
    Evaluation episodes are not cut."""
    eval_every: int = 10_000
    """Environment steps between evaluations (and rows of progress.csv)."""
    eval_episodes: int = 10
    """Deterministic-policy episodes per evaluation, run on separate environments."""
    fused_eval: bool = False
    """Step the evaluation episodes inside the training chunks, in the same batched env step as the
    training envs, instead of in a program of their own between chunks. Each evaluation still
    follows the policy of the step it is logged at; its row is written once its episodes are over,
    ceil(episode_length / (eval_every / num_envs)) chunks later. Worth it where an env step costs
    about the same for a few more envs (MJX on a GPU): the evaluation then costs almost nothing.
    A fused run has no separate warm-up program either: its first chunk collects the warm-up (the
    updates start once learning_starts transitions are stored), so its rows fall at 0, eval_every,
    2 eval_every, ... The fused step batches differently from the separate one, so a fused run's
    numbers differ from a separate run's by float rounding (then chaos). On several devices in
    data mode every device steps all the episodes, in a batch of their own."""
    checkpoint_every: int = 100_000
    """Environment steps between full-state checkpoints, rounded up to whole chunks (eval_every);
    one is also written at the end and when the run is interrupted."""
    keep_checkpoints: int = 2
    """Checkpoints kept in the run directory; older ones are deleted once a newer one is complete."""
    devices: int | None = None
    """Devices to train on: None uses every device (of every process, under jax.distributed); 1 is
    the single-device program."""
    device_mode: DeviceMode = "data"
    """How several devices share the run: 'data' (each device steps num_envs/N envs, keeps
    buffer_size/N transitions and samples batch_size/N rows per update; gradients are averaged, so
    every device holds the same agents) or 'seeds' (the num_seeds independent agents are split
    across the devices)."""
    output_dir: str | None = None
    """Run directory; default runs/<env>-<timestamp>. It must not exist yet."""
    sac: SACConfig = dataclasses.field(default_factory=SACConfig)
    """Algorithm settings."""

    @property
    def variants(self) -> tuple[str, tuple] | None:
        """(field, values) of the variants that share the program (`variant_specs`, `buffer_sizes` or
        `optimizers`), None for a run of one variant."""
        if self.variant_specs:
            return "variant", self.variant_specs
        if self.buffer_sizes:
            return "buffer_size", self.buffer_sizes
        if self.optimizers:
            return "optimizer", self.optimizers
        return None

    @property
    def num_variants(self) -> int:
        """Variants trained side by side in one program."""
        return len(self.variants[1]) if self.variants else 1

    @property
    def num_agents(self) -> int:
        """Agents in the program: num_seeds of each variant, variant-major."""
        return self.num_variants * self.num_seeds

    def agent_seeds(self) -> list[int]:
        """The seed of each agent, in the order of the program's leading axis."""
        return [self.seed + s for _ in range(self.num_variants) for s in range(self.num_seeds)]

    def agent_variants(self) -> tuple[str, list] | None:
        """(field, each agent's value) when variants share the program, else None."""
        if not self.variants:
            return None
        field, values = self.variants
        return field, [v for v in values for _ in range(self.num_seeds)]


class Schedule(NamedTuple):
    """How a run's env steps divide into the prefill and the training chunks."""

    prefill_steps: int  # batched env steps of the warm-up, before any update
    chunk_steps: int  # batched env steps per training chunk
    num_chunks: int

    def env_steps_after(self, chunk: int, num_envs: int) -> int:
        return (self.prefill_steps + chunk * self.chunk_steps) * num_envs

    def end(self, num_envs: int) -> int:
        """Env steps per agent once every chunk has run: total_steps rounded up to whole chunks."""
        return self.env_steps_after(self.num_chunks, num_envs)


def make_schedule(config: TrainConfig) -> Schedule:
    """A fused run (config.fused_eval) has no prefill: its first chunk collects the warm-up, so
    that one program does all the stepping, and its rows fall at multiples of eval_every."""
    prefill = 0 if config.fused_eval else math.ceil(config.learning_starts / config.num_envs)
    chunk = max(1, config.eval_every // config.num_envs)
    remaining = max(0, config.total_steps - prefill * config.num_envs)
    return Schedule(prefill, chunk, math.ceil(remaining / (chunk * config.num_envs)))


def checkpoint_chunks(checkpoint_every: int, chunk_env_steps: int) -> int:
    """Chunks between checkpoints: checkpoint_every env steps rounded up to whole chunks, at least one."""
    return max(1, math.ceil(checkpoint_every / chunk_env_steps))


def to_dict(config: TrainConfig) -> dict:
    return dataclasses.asdict(config)


# Fields whose default is not the behaviour of the configs written before they existed: a run
# directory without the field gets this value, so that it trains and acts as it did.
_BEFORE_THE_FIELD = {"obs_clip": None}


def from_dict(data: dict) -> TrainConfig:
    sac = {**_BEFORE_THE_FIELD, **data.get("sac", {})}
    # Before the report's exact initialisation took the name 'report' (written along with
    # variant_specs), that name meant the fan-in scheme now called 'fanin'.
    if "variant_specs" not in data and sac.get("init") == "report":
        sac["init"] = "fanin"
    if "hidden_sizes" in sac:
        sac["hidden_sizes"] = tuple(sac["hidden_sizes"])
    train = {**data, "sac": SACConfig(**sac)}
    for name in ("buffer_sizes", "optimizers", "variant_specs"):
        if name in train:
            train[name] = tuple(train[name])
    return TrainConfig(**train)
