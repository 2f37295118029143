"""params.yaml, parsed once into typed, validated settings: one frozen dataclass per section.

    settings = load_settings("params.yaml")        every entry point, before any compute
    settings.train.epochs, settings.demo_settings("adroit-door"), settings.policy_config(variant, shapes)

Every key has a type, a range and a docstring; the coercion is `fields.build`, the same that
`PolicyConfig` uses. Unknown keys, missing sections, empty lists and out-of-range values fail with
one line naming the key path:

    train.seeds: expected a non-empty list of integers, got []

Parsing imports no simulator and no torch: task and camera names are checked against the static suite
registry (`envs.SUITES`), head and encoder settings against the method and modality registries.
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass, field, fields
from pathlib import Path

from ..config import KERNELS, METHOD_SPECS, MODALITY_SPECS, ImageEncoderConfig, PolicyConfig
from ..envs import CLOUD_FRAMES, SUITES, Suite, suite_of
from ..fields import (
    SettingsError,
    at_least,
    build,
    choices,
    convert,
    convert_fields,
    fail,
    fraction,
    nonempty,
    positive,
    resolve,
)
from .files import read_params
from .latency_heads import selected_heads

PARAMS = Path("params.yaml")


# ------------------------------------------------------------------------------------------ demos

# numpy's seeds (np.random.seed, MetaWorld's MT1) are 32-bit unsigned.
SEEDS_BELOW = 2**32

# What a profile's and a variant's names may hold: both name folders (data/, runs/, results/) and DVC stages.
SCALE_NAME = r"[a-z0-9][a-z0-9_-]*"
VARIANT_NAME = r"[A-Za-z0-9][A-Za-z0-9_.-]*"


def check_seed(seed: int, where: str) -> int:
    """`seed`, or one line naming `where` (a flag or a key) when numpy could not take it."""
    if not 0 <= seed < SEEDS_BELOW:
        fail(where, f"expected an integer in [0, {SEEDS_BELOW}), got {seed}")
    return seed


@dataclass(frozen=True)
class DemoSettings:
    """The demo and observation settings of one task: `demos`, with its suite's section on top."""

    n_demos: int = field(metadata=at_least(1))
    """Successful expert episodes kept per task (paper: 10)."""
    max_attempts: int = field(metadata=at_least(1))
    """Expert episodes tried at most before the stage fails."""
    episode_length: int = field(metadata=at_least(1))
    """Steps per demo episode at most (DP3: 200)."""
    seed: int = field(metadata={"min": 0, "below": SEEDS_BELOW})
    """Seed of the episode starts (demo and evaluation splits)."""
    camera: str
    """The camera of the RGB frames and point clouds."""
    image_size: int = field(metadata=at_least(1))
    """Side of the square RGB frames (DP3: 84)."""
    depth_size: int = field(metadata=at_least(1))
    """Side of the square depth frames the point clouds come from."""
    n_points: int = field(metadata=at_least(1))
    """Points per cloud after farthest-point sampling (DP3's MetaWorld tasks: 512)."""
    crop_box: tuple[tuple[float, float, float], tuple[float, float, float]]
    """((x, y, z) min, (x, y, z) max) of the kept points, metres, in `cloud_frame` after `cloud_rotation`."""
    stop_at_success: bool = True
    """End a MetaWorld demo at its first success; false: run it to `episode_length`, keeping the frames after
    success, as DP3's demo script does (`authors.DP3_DEMOS`). Adroit's demos run their full length either way."""
    success_steps: int = field(default=1, metadata=at_least(1))
    """Steps in success a kept MetaWorld demo needs (DP3's demo script: 5, with stop_at_success false);
    Adroit's demos count if they succeed at their last step (DP3's Adroit protocol)."""
    cloud_frame: str = field(default="world", metadata=choices(*CLOUD_FRAMES))
    """world: the simulation's frame; camera: the camera's own axes (x right, y up, z back), the frame
    DP3's point-cloud generator returns in MetaWorld (`envs/observations.py`)."""
    cloud_rotation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Degrees about x, y, z: points become `p @ R.T`, R = Rx . Ry . Rz, before the crop (DP3: 61.4, -7, 0)."""
    pixel_centres: bool = True
    """Unproject through pixel centres; false: through pixel corners, as DP3's generator (Open3D) does
    (`envs.observations.pixel_rays`: it decides which table pixels DP3's crop keeps)."""
    camera_pos: tuple[float, float, float] | None = None
    """A new position of `camera`, metres (DP3 moves corner2 to 0.6, 0.295, 0.8); null: the model's."""
    depth_clip: tuple[float, float] | None = None
    """(znear, zfar) of the camera as fractions of the model's extent (MuJoCo `vis.map`; DP3: 0.1, 1.5);
    null: the model's."""
    proprio: str | None = None
    """Which `agent_pos` the suite makes (its `dims`; MetaWorld: hand_gripper, 4-d, or DP3's hand_fingers,
    9-d); null: the suite's first."""
    expert: dict | None = None
    """The expert's own settings, checked by the suite's expert factory (MetaWorld's take none)."""

    def __post_init__(self) -> None:
        if self.stop_at_success and self.success_steps > 1:
            fail("demos.success_steps", f"a demo that stops at its first success has one step in success, got "
                 f"{self.success_steps}; set demos.stop_at_success: false to need more")  # fmt: skip
        _check_crop_box(self.crop_box, "demos.crop_box")
        _check_depth_clip(self.depth_clip, "demos.depth_clip")

    def env_settings(self) -> dict:
        """The keyword arguments every suite's environment takes."""
        return {key: getattr(self, key) for key in ENV_SETTINGS}


def _check_depth_clip(clip, path: str) -> None:
    if clip is not None and not 0 < clip[0] < clip[1]:
        fail(path, f"expected (znear, zfar) with 0 < znear < zfar, got {list(clip)}")


def _check_crop_box(box, path: str) -> None:
    low, high = box
    if not all(a < b for a, b in zip(low, high)):
        fail(path, f"expected (min xyz, max xyz) with min < max on every axis, got {[list(low), list(high)]}")


# What an environment is built from; the rest of DemoSettings is the demos stage's own.
ENV_SETTINGS = (
    "seed", "episode_length", "camera", "image_size", "depth_size", "crop_box", "n_points",
    "cloud_frame", "cloud_rotation", "pixel_centres", "camera_pos", "depth_clip", "proprio",
)  # fmt: skip
_DEMO_KEYS = tuple(f.name for f in fields(DemoSettings))


def _partial_demo_settings(data, path: str) -> dict:
    """Some DemoSettings keys, each checked under its own path (a layer of `demos` + suite sections)."""
    if not isinstance(data, dict):
        fail(path, f"expected a mapping of some of {', '.join(_DEMO_KEYS)}, got {data!r}")
    values = convert_fields(DemoSettings, data, path)
    if "crop_box" in values:
        _check_crop_box(values["crop_box"], f"{path}.crop_box")
    if "depth_clip" in values:
        _check_depth_clip(values["depth_clip"], f"{path}.depth_clip")
    return values


def _task_list(data, path: str, may_be_empty: bool = False) -> tuple[str, ...]:
    tasks = convert(tuple[str, ...], data, path, {} if may_be_empty else nonempty())
    for task in tasks:
        try:
            suite_of(task)
        except ValueError as error:
            fail(path, str(error).removeprefix("task: "))
    return tasks


@dataclass(frozen=True)
class SuiteSection:
    """A suite's params section (`adroit:`): its tasks, keys shared by them, and per-task keys."""

    tasks: tuple[str, ...]
    shared: dict
    per_task: dict


def _suite_section(data, suite: Suite) -> SuiteSection:
    section = suite.section
    if not isinstance(data, dict):
        fail(section, "expected a mapping with `tasks`, shared demo settings and one mapping per task")
    if "tasks" not in data:
        fail(f"{section}.tasks", "missing; expected a list of the suite's tasks (empty: none)")
    tasks = _task_list(data["tasks"], f"{section}.tasks", may_be_empty=True)
    outside = [task for task in tasks if task not in suite.tasks]
    if outside:
        fail(f"{section}.tasks", f"{outside[0]!r} is not a task of the {suite.name} suite ({', '.join(suite.tasks)})")
    rest = {key: value for key, value in data.items() if key != "tasks"}
    per_task = {
        task: _partial_demo_settings(rest.pop(task), f"{section}.{task}") for task in suite.tasks if task in rest
    }
    return SuiteSection(tasks, _partial_demo_settings(rest, section), per_task)


# ----------------------------------------------------------------------------------------- others


@dataclass(frozen=True)
class OptimizerSettings:
    """AdamW with a cosine schedule after linear warm-up."""

    lr: float = field(metadata=positive())
    """Peak learning rate."""
    betas: tuple[float, float] = field(metadata=fraction())
    """AdamW's (beta1, beta2)."""
    weight_decay: float = field(metadata=at_least(0))
    """AdamW's decoupled weight decay."""
    warmup_steps: int = field(metadata=at_least(0))
    """Optimizer steps of linear warm-up from 0 to `lr`."""
    ema: bool
    """Evaluate (and save) an exponential moving average of the weights (Diffusion Policy's warm-up EMA)."""


@dataclass(frozen=True)
class VariantSettings:
    """A method x modality with its head, encoder and optimizer; runs are variant x task x seed."""

    method: str = field(metadata=choices(METHOD_SPECS))
    """The action head (`config.METHOD_SPECS`)."""
    modality: str = field(metadata=choices(MODALITY_SPECS))
    """The observation encoder (`config.MODALITY_SPECS`)."""
    optim: OptimizerSettings
    """Its optimizer."""
    head: dict = field(default_factory=dict)
    """The method's config fields (DenseConfig, ...); missing ones take their defaults."""
    encoder: dict = field(default_factory=dict)
    """The modality's config fields (PointCloudEncoderConfig, ...); missing ones take their defaults."""
    policy: dict = field(default_factory=dict)
    """This variant's own values of `policy` keys (`POLICY_KEYS`), e.g. `{condition: per_step}` for an ablation."""


@dataclass(frozen=True)
class TrainSettings:
    """The training grid (variants x tasks x seeds) and its schedule."""

    variants: tuple[str, ...] = field(metadata=nonempty())
    """Keys of `variants` to train."""
    tasks: tuple[str, ...] = field(metadata=nonempty())
    """Tasks to train on; each needs its demos stage (`demos.tasks` or its suite section's `tasks`)."""
    seeds: tuple[int, ...] = field(metadata={"nonempty": True, "min": 0, "below": SEEDS_BELOW})
    """Training seeds (paper: 0, 1, 2)."""
    epochs: int = field(metadata=at_least(1))
    """Passes over the demo windows."""
    eval_every: int = field(metadata=at_least(1))
    """Epochs between test points (a policy is saved at each, and at the last epoch)."""
    batch_size: int = field(metadata=at_least(1))
    """Windows per optimizer step."""
    precision: str = field(default="fp32", metadata=choices("fp32", "bf16"))
    """`bf16`: forward and loss under bfloat16 autocast (and TF32 matmuls on CUDA); `fp32` everywhere
    else, and in every determinism test."""
    kernels: str = field(default="exact", metadata=choices(*KERNELS))
    """`exact`: torch's own kernels, whose bits every committed run has; `fast`: DP3's and Diffusion
    Policy's UNet convolutions each as one GEMM (4.7x DP3's training step at 512-1024-2048 on one CPU
    thread), which sums in another order: about 1e-6 apart per convolution, so other bits. Training and
    evaluation both compute with it."""
    save_every_min: float = field(default=10.0, metadata=at_least(0))
    """Minutes between two saves of the full training state (besides every test point); 0: every
    epoch. A killed run resumes from its last save to the same end state."""
    threads: int | None = field(default=1, metadata=at_least(1))
    """Torch intra-op threads of one run; null: torch's default, one per core. The sweep runs one run
    per core, and a CPU run's losses depend on the thread count in their last bits."""
    extra_variants: tuple[str, ...] = ()
    """A second grid, extra_variants x extra_tasks x seeds, for variants not run on every task (the
    paper's ablation on its four ablation tasks); none of them is in `variants`."""
    extra_tasks: tuple[str, ...] = ()
    """The tasks of the second grid (empty exactly when extra_variants is)."""
    extra_epochs: int | None = field(default=None, metadata=at_least(1))
    """The second grid's epochs; null: `epochs` (a smoke-sized ablation beside a main grid that learns)."""
    extra_eval_every: int | None = field(default=None, metadata=at_least(1))
    """The second grid's epochs between test points; null: `eval_every`."""

    def __post_init__(self) -> None:
        if self.eval_every > self.epochs:
            fail(
                "train.eval_every",
                f"{self.eval_every} is larger than train.epochs={self.epochs}; no test point would be saved",
            )
        epochs, eval_every = self.grid_epochs(extra=True)
        if eval_every > epochs:
            key = "extra_eval_every" if self.extra_eval_every is not None else "extra_epochs"
            fail(
                f"train.{key}",
                f"the extra grid's eval_every ({eval_every}) is larger than its epochs ({epochs}); "
                "no test point would be saved",
            )
        for name in ("variants", "tasks", "seeds", "extra_variants", "extra_tasks"):
            values = getattr(self, name)
            if len(set(values)) < len(values):
                fail(f"train.{name}", f"lists {next(v for v in values if values.count(v) > 1)!r} twice")
        if bool(self.extra_variants) != bool(self.extra_tasks):
            empty = "extra_tasks" if self.extra_variants else "extra_variants"
            fail(f"train.{empty}", "expected a non-empty list: the extra grid needs variants and tasks")
        both = [name for name in self.extra_variants if name in self.variants]
        if both:
            fail("train.extra_variants", f"{both[0]!r} is also in train.variants; a variant is in one grid")

    def grid_epochs(self, extra: bool) -> tuple[int, int]:
        """(epochs, eval_every) of the main grid's runs, or of the extra grid's."""
        if not extra:
            return self.epochs, self.eval_every
        epochs = self.epochs if self.extra_epochs is None else self.extra_epochs
        return epochs, self.eval_every if self.extra_eval_every is None else self.extra_eval_every


@dataclass(frozen=True)
class EvaluateSettings:
    """DP3's protocol: seeded episodes of the `eval` split at every test point."""

    episodes: int = field(metadata=at_least(1))
    """Episodes per test point (paper: 20)."""
    episode_length: int = field(metadata=at_least(1))
    """Steps per MetaWorld episode at most (DP3: 200); suites scored at their last step keep their own."""
    extra_episodes: int | None = field(default=None, metadata=at_least(1))
    """Episodes per test point of the extra grid's runs (`train.extra_variants`); null: `episodes`."""
    batch_episodes: int = field(default=1, metadata=at_least(1))
    """Episodes of a test point run in lockstep, one batched policy call for all of them (Diffusion Policy's
    vectorised runners); 1: one at a time. A batch changes the policy's arithmetic in its last bits, so an
    outcome can depend on it: DVC tracks it."""
    workers: int = field(default=1, metadata=at_least(1))
    """Worker processes that run a run's evaluation episodes in parallel (each with its own simulators and
    one torch thread), a batch of episodes at a time; the successes are the same for any number."""


@dataclass(frozen=True)
class LatencySettings:
    """The `latency` stage: inference latency, the horizon sweep and training cost per head."""

    heads: tuple[str, ...] = field(metadata=nonempty())
    """Timed heads (`latency_heads.HEADS` names)."""
    repeats: int = field(metadata=at_least(1))
    """Timed inference calls at T = 16."""
    warmup: int = field(metadata=at_least(0))
    """Untimed calls before them."""
    sweep_repeats: int = field(metadata=at_least(1))
    """Timed calls per horizon of the sweep."""
    sweep_warmup: int = field(metadata=at_least(0))
    """Untimed calls per horizon."""
    horizons: tuple[int, ...] = field(metadata={"nonempty": True, "min": 1})
    """Horizons of the sweep (paper Figure 2b)."""
    train_batch: int = field(metadata=at_least(1))
    """Batch size of the timed training steps."""
    train_steps: int = field(metadata=at_least(1))
    """Timed training steps per head."""
    threads: int | None = field(default=None, metadata=at_least(1))
    """torch intra-op threads; null: torch's default (one per core)."""

    def __post_init__(self) -> None:
        selected_heads(self.heads)


@dataclass(frozen=True)
class SweepSettings:
    """The slurm backend's job resources; null leaves one to the cluster's default."""

    partition: str | None = None
    """SLURM partition."""
    timeout_min: int | None = field(default=None, metadata=at_least(1))
    """Time limit per run, minutes."""
    cpus_per_task: int | None = field(default=None, metadata=at_least(1))
    """CPUs (and torch threads) per run."""
    gpus_per_node: int | None = field(default=None, metadata=at_least(0))
    """GPUs per run."""
    mem_gb: float | None = field(default=None, metadata=positive())
    """Memory per run, GB."""
    array_parallelism: int | None = field(default=None, metadata=at_least(1))
    """Runs of an array on the cluster at once, at most."""


# PolicyConfig fields a profile's `policy:` section may set; the others come from the variant or the store.
POLICY_KEYS = (
    "horizon",
    "n_obs_steps",
    "n_action_steps",
    "d_model",
    "proprio_hidden",
    "proprio_mask_prob",
    "condition",
)
# Sections that only hold YAML anchors the variants refer to (`*dense_head`); not read otherwise.
ANCHOR_SECTIONS = ("heads", "encoders", "optimizers")


@dataclass(frozen=True)
class Budget:
    """The training and evaluation budget of one grid's runs (`Settings.budget`)."""

    epochs: int
    eval_every: int
    episodes: int
    """Evaluation episodes per test point."""

    @property
    def test_points(self) -> list[int]:
        """The epochs saved and evaluated: every eval_every epochs, and always the last epoch."""
        return sorted({*range(self.eval_every, self.epochs + 1, self.eval_every), self.epochs})


@dataclass(frozen=True)
class Settings:
    """All of params.yaml."""

    scale: str
    """Which profile this is (`cpu`, `paper`, ...); every result records it."""
    demos: DemoSettings
    """Demo settings of every task (without `tasks`)."""
    demo_tasks: tuple[str, ...]
    """`demos.tasks`: the tasks of the `demos` stage."""
    suites: dict[str, SuiteSection]
    """Suite sections that overlay `demos` (`adroit`), by suite name."""
    policy: dict
    """PolicyConfig fields shared by every run (`POLICY_KEYS`)."""
    variants: dict[str, VariantSettings]
    train: TrainSettings
    evaluate: EvaluateSettings
    latency: LatencySettings
    sweep: SweepSettings

    def budget(self, extra: bool) -> Budget:
        """What the main grid's runs, or the extra grid's, train and are evaluated for."""
        epochs, eval_every = self.train.grid_epochs(extra)
        episodes = self.evaluate.extra_episodes if extra else None
        return Budget(epochs, eval_every, self.evaluate.episodes if episodes is None else episodes)

    def tasks_with_demos(self) -> tuple[str, ...]:
        return (*self.demo_tasks, *(task for section in self.suites.values() for task in section.tasks))

    def demo_settings(self, task: str) -> DemoSettings:
        """`demos`, and for a task of an overlaying suite its section's shared keys and then its own."""
        suite = suite_of(task)
        settings = self.demos if suite.section == "demos" else self._overlaid_demo_settings(task, suite)
        forms = suite.proprio_forms(task)
        if settings.proprio is not None and settings.proprio not in forms:
            where = "demos" if suite.section == "demos" else suite.section
            fail(
                f"{where}.proprio",
                f"unknown value {settings.proprio!r} for {task}; expected one of {', '.join(forms)}",
            )
        return settings

    def _overlaid_demo_settings(self, task: str, suite: Suite) -> DemoSettings:
        if suite.name not in self.suites:
            fail(suite.section, f"missing section in params.yaml (the demo settings of {task})")
        section = self.suites[suite.name]
        if task not in section.per_task:
            fail(f"{suite.section}.{task}", "missing section in params.yaml (camera, crop_box and expert of the task)")
        merged = {key: getattr(self.demos, key) for key in _DEMO_KEYS} | section.shared | section.per_task[task]
        return DemoSettings(**merged)

    def demo_key(self, task: str, key: str) -> str:
        """The params key that gives `task` its demo setting `key`: its own section's, its suite section's
        shared one, or `demos.<key>`."""
        suite = suite_of(task)
        section = self.suites.get(suite.name)
        if section is not None and key in section.per_task.get(task, {}):
            return f"{suite.section}.{task}.{key}"
        if section is not None and key in section.shared:
            return f"{suite.section}.{key}"
        return f"demos.{key}"

    def check_expert(self, task: str) -> None:
        """The task's expert settings, checked against its suite's settings dataclass."""
        suite, expert = suite_of(task), self.demo_settings(task).expert
        where = f"{suite.section}.{task}.expert" if suite.section != "demos" else "demos.expert"
        if suite.expert_settings is not None:
            build(resolve(suite.expert_settings), expert, where)
        elif expert:
            fail(where, f"the {suite.name} experts take no settings, got {expert!r}")

    def env_settings(self, task: str) -> dict:
        """What evaluation builds the task's environment with: its demo settings, and, for suites that
        stop at the first success, the evaluation's own episode length."""
        settings = self.demo_settings(task).env_settings()
        if not suite_of(task).scored_at_last_step:
            settings["episode_length"] = self.evaluate.episode_length
        return settings

    def task_shapes(self, task: str) -> dict[str, tuple[int, ...]]:
        """Per-step shapes of the task's actions and observations, as its environment makes them."""
        demo = self.demo_settings(task)
        return suite_of(task).array_shapes(task, demo.image_size, demo.n_points, demo.proprio)

    def variant(self, name: str) -> VariantSettings:
        if name not in self.variants:
            fail("variant", f"unknown value {name!r}; expected one of {', '.join(self.variants)}")
        return self.variants[name]

    def policy_config(self, variant: str, store_shapes: dict[str, tuple]) -> PolicyConfig:
        """PolicyConfig of a variant, sized from the demo store (action, proprio and store-sized encoder fields)."""
        settings = self.variant(variant)
        encoder = dict(settings.encoder)
        for key, array in MODALITY_SPECS[settings.modality].sized_from_store.items():
            encoder[key] = store_shapes[array][-1]
        return PolicyConfig.from_dict({
            **self.policy, **settings.policy, "method": settings.method, "modality": settings.modality,
            "action_dim": store_shapes["action"][-1], "proprio_dim": store_shapes["agent_pos"][-1],
            "head": settings.head, "encoder": encoder,
        })  # fmt: skip


def parse_settings(params, where: str = "params.yaml") -> Settings:
    """Settings from a parsed params mapping; one SettingsError line for the first thing wrong."""
    if not isinstance(params, dict):
        fail(where, "expected a mapping of sections (demos, policy, variants, train, evaluate, latency, ...)")
    required = ("scale", "demos", "policy", "variants", "train", "evaluate", "latency")
    optional = ("sweep", *ANCHOR_SECTIONS, *(suite.section for suite in SUITES.values() if suite.section != "demos"))
    unknown = sorted(set(params) - set(required) - set(optional), key=str)
    if unknown:
        fail(unknown[0], f"unknown section in {where}; expected some of {', '.join((*required, *optional))}")
    for name in required:
        if name not in params:
            fail(name, f"missing section in {where}; {_SECTION_CONTENT[name]}")
    for name in ANCHOR_SECTIONS:
        if name in params and not isinstance(params[name], dict):
            fail(name, "expected a mapping of YAML anchors (`name: &name {...}`)")

    demos = params["demos"]
    if not isinstance(demos, dict) or "tasks" not in demos:
        fail("demos.tasks", "missing; expected a non-empty list of tasks")
    demo_tasks = _task_list(demos["tasks"], "demos.tasks")
    base = [task for task in demo_tasks if suite_of(task).section != "demos"]
    if base:
        fail("demos.tasks", f"{base[0]!r} belongs in the `{suite_of(base[0]).section}` section's tasks")
    demo_settings = build(DemoSettings, {key: value for key, value in demos.items() if key != "tasks"}, "demos")
    suites = {
        suite.name: _suite_section(params[suite.section], suite)
        for suite in SUITES.values() if suite.section != "demos" and suite.section in params
    }  # fmt: skip

    policy = params["policy"]
    if not isinstance(policy, dict):
        fail("policy", f"expected a mapping of some of {', '.join(POLICY_KEYS)}")
    _check_policy_keys(policy, "policy")

    variants = params["variants"]
    if not isinstance(variants, dict) or not variants:
        fail("variants", "expected a non-empty mapping of variant name -> {method, modality, head, encoder, optim}")
    for name in variants:
        if not re.fullmatch(VARIANT_NAME, str(name)):
            fail(f"variants.{name}", "expected a variant name of letters, digits, -, _ and . (it names folders and "
                 f"stages), got {str(name)!r}")  # fmt: skip
    variants = {str(name): build(VariantSettings, value, f"variants.{name}") for name, value in variants.items()}
    for name, variant in variants.items():
        _check_policy_keys(variant.policy, f"variants.{name}.policy")
        build(METHOD_SPECS[variant.method].config, variant.head, f"variants.{name}.head")
        build(MODALITY_SPECS[variant.modality].config, variant.encoder, f"variants.{name}.encoder")

    scale = convert(str, params["scale"], "scale")
    if not re.fullmatch(SCALE_NAME, scale):
        fail(
            "scale", f"expected a profile name of lower-case letters, digits, - and _ (it names folders), got {scale!r}"
        )
    settings = Settings(
        scale=scale, demos=demo_settings, demo_tasks=demo_tasks, suites=suites,
        policy=dict(policy), variants=variants, train=build(TrainSettings, params["train"], "train"),
        evaluate=build(EvaluateSettings, params["evaluate"], "evaluate"),
        latency=build(LatencySettings, params["latency"], "latency"),
        sweep=build(SweepSettings, params.get("sweep"), "sweep"),
    )  # fmt: skip
    _check_grid(settings)
    _check_demos(settings)
    return settings


def _check_policy_keys(policy: dict, path: str) -> None:
    """Values are checked with the rest of a run's PolicyConfig (`_check_grid`); the keys here."""
    unknown = sorted(set(policy) - set(POLICY_KEYS), key=str)
    if unknown:
        expected = f"expected one of {', '.join(POLICY_KEYS)} (the rest comes from the variant and the demos)"
        fail(f"{path}.{unknown[0]}", f"unknown key; {expected}")


_SECTION_CONTENT = {
    "scale": "expected the profile's name (quick, cpu, paper, ...)",
    "demos": "expected `tasks` and the demo settings (n_demos, max_attempts, episode_length, seed, camera, ...)",
    "policy": f"expected the PolicyConfig fields every run shares ({', '.join(POLICY_KEYS)})",
    "variants": "expected variant name -> {method, modality, head, encoder, optim}",
    "train": "expected variants, tasks, seeds, epochs, eval_every and batch_size",
    "evaluate": "expected episodes and episode_length",
    "latency": "expected heads, repeats, warmup, sweep_repeats, sweep_warmup, horizons, train_batch, train_steps, "
    "threads",
}


def _check_grid(settings: Settings) -> None:
    """The training grid refers to known variants and to tasks with demos; every variant builds."""
    train = settings.train
    for key in ("variants", "extra_variants"):
        for name in getattr(train, key):
            if name not in settings.variants:
                fail(f"train.{key}", f"unknown variant {name!r}; expected some of {', '.join(settings.variants)}")
    with_demos = settings.tasks_with_demos()
    for key in ("tasks", "extra_tasks"):
        for task in _task_list(getattr(train, key), f"train.{key}") if getattr(train, key) else ():
            if task not in with_demos:
                fail(f"train.{key}", f"{task!r} has no demos stage; add it to `{suite_of(task).section}.tasks`")
    # Also the sections of tasks a profile leaves out, so that listing one again cannot reveal a typo.
    sectioned = (task for section in settings.suites.values() for task in section.per_task)
    for task in dict.fromkeys((*with_demos, *sectioned)):
        settings.check_expert(task)
    for name in (*train.variants, *train.extra_variants):
        _placeholder_config(settings, name)


def _placeholder_config(settings: Settings, name: str) -> PolicyConfig:
    """A variant's PolicyConfig with placeholder dimensions (the store sets only action, proprio and state
    sizes): its cross-field rules (heads divide d_model, the UNet's levels divide the horizon, ...) hold."""
    try:
        return settings.policy_config(name, {"action": (1,), "agent_pos": (1,), "state": (1,)})
    except SettingsError as error:
        message = str(error)
        prefix = f"variants.{name}." if message.startswith(("head.", "encoder.")) else "policy."
        raise SettingsError(prefix + message) from None


def _check_demos(settings: Settings) -> None:
    """Each task's demo settings against its suite's model and against every variant that may train on
    it: rules that the demos stage would find only after its rollouts, or training at its first batch."""
    with_demos = settings.tasks_with_demos()
    sectioned = (task for section in settings.suites.values() for task in section.per_task)
    for task in dict.fromkeys((*with_demos, *sectioned)):
        demo, key = settings.demo_settings(task), functools.partial(settings.demo_key, task)
        cameras = suite_of(task).camera_names(task)
        if cameras is not None and demo.camera not in cameras:
            fail(key("camera"), f"unknown camera {demo.camera!r} for {task}; expected one of {', '.join(cameras)}")
        # An upper bound only: how many pixels fall in the crop box depends on the scene.
        if demo.n_points > demo.depth_size**2:
            fail(
                key("n_points"),
                f"{demo.n_points} is more than the {demo.depth_size**2} pixels of the depth frames "
                f"({key('depth_size')} {demo.depth_size}); every point cloud would repeat points",
            )
        if demo.max_attempts < demo.n_demos:
            fail(
                key("max_attempts"),
                f"{demo.max_attempts} expert episodes cannot give {key('n_demos')} {demo.n_demos} successful ones",
            )
    # Every variant, not only the grid's: `train --variant` runs any of them on a task with demos.
    for name in settings.variants:
        config = _placeholder_config(settings, name)
        for task in with_demos:
            _check_variant_on_task(settings, name, config, task)


def _check_variant_on_task(settings: Settings, name: str, config: PolicyConfig, task: str) -> None:
    demo, key = settings.demo_settings(task), functools.partial(settings.demo_key, task)
    encoder = config.encoder
    if isinstance(encoder, ImageEncoderConfig):
        images = [array for array, shape in settings.task_shapes(task).items() if len(shape) == 3]
        for camera in encoder.cameras:
            if camera not in images:
                fail(
                    f"variants.{name}.encoder.cameras",
                    f"{camera!r} is not an image of the {task} demos; expected some of {', '.join(images)}",
                )
        if encoder.crop_size > demo.image_size:
            fail(
                f"variants.{name}.encoder.crop_size",
                f"{encoder.crop_size} is larger than {key('image_size')} {demo.image_size}",
            )
    # The shortest episode that holds a training window (`data.SequenceDataset`: the first To - 1 steps
    # and the last Ta - 1 padded); demo episodes are at most episode_length steps long.
    shortest = config.horizon - config.n_obs_steps - config.n_action_steps + 2
    if demo.episode_length < shortest:
        fail(
            key("episode_length"),
            f"{demo.episode_length} steps are fewer than the {shortest} of {name}'s shortest training window "
            f"(horizon {config.horizon} - n_obs_steps {config.n_obs_steps} - n_action_steps "
            f"{config.n_action_steps} + 2); no {task} demo could train it",
        )


def load_settings(path: str | Path = PARAMS) -> Settings:
    """The settings of a params file or profile (`files`: strict YAML, overlays laid over what they
    extend); an error names the key path and, where it was written, the file and line."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no params file (run from the repository root)")
    params, lines = read_params(path)
    try:
        return parse_settings(params, str(path))
    except SettingsError as error:
        raise SettingsError(lines.annotate(_belongs_elsewhere(str(error)))) from None


def _belongs_elsewhere(message: str) -> str:
    """An unknown key's error, with where that key is valid when it is valid at another depth (`epochs`
    indented under `evaluate` instead of `train`)."""
    key, _, problem = message.partition(": ")
    if not problem.startswith(("unknown key", "unknown section")):
        return message
    name = key.rpartition(".")[2]
    homes = [where for where, names in _KEYS_BY_SECTION.items() if name in names and where != key.rpartition(".")[0]]
    return f"{message}; `{name}` is a key of {' and '.join(homes)}" if homes else message


_KEYS_BY_SECTION = {
    "the top level": (
        "scale",
        "demos",
        "policy",
        "variants",
        "train",
        "evaluate",
        "latency",
        "sweep",
        *ANCHOR_SECTIONS,
    ),
    "demos": ("tasks", *_DEMO_KEYS),
    "policy": POLICY_KEYS,
    "variants.<name>": tuple(f.name for f in fields(VariantSettings)),
    "variants.<name>.optim": tuple(f.name for f in fields(OptimizerSettings)),
    "train": tuple(f.name for f in fields(TrainSettings)),
    "evaluate": tuple(f.name for f in fields(EvaluateSettings)),
    "latency": tuple(f.name for f in fields(LatencySettings)),
    "sweep": tuple(f.name for f in fields(SweepSettings)),
}
