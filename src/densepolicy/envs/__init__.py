"""Simulated environment suites behind one interface, each a `Suite` record in `SUITES`.

Importing this package loads no simulator: a suite's environment and expert are `module:attribute`
paths, imported on first use, so settings can be checked (task names included) before MuJoCo,
MetaWorld or a GL context exist. Rendering needs `runtime.setup(gl=True)` first.

Adding a suite: its environment (a `MujocoEnv` subclass, `envs/base.py`) and expert in one file,
one `Suite` entry here, a params section with its tasks and demo settings, and a demos stage in
dvc.yaml for it (README, "How to add a suite").
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from ..fields import resolve

# MetaWorld v3's task names (metaworld 3.1.1's ALL_V3_ENVIRONMENTS, checked by tests/envs/test_envs.py),
# listed here so that a task can be validated without importing MetaWorld.
METAWORLD_TASKS = (
    "assembly-v3", "basketball-v3", "bin-picking-v3", "box-close-v3", "button-press-topdown-v3",
    "button-press-topdown-wall-v3", "button-press-v3", "button-press-wall-v3", "coffee-button-v3",
    "coffee-pull-v3", "coffee-push-v3", "dial-turn-v3", "disassemble-v3", "door-close-v3", "door-lock-v3",
    "door-open-v3", "door-unlock-v3", "hand-insert-v3", "drawer-close-v3", "drawer-open-v3",
    "faucet-open-v3", "faucet-close-v3", "hammer-v3", "handle-press-side-v3", "handle-press-v3",
    "handle-pull-side-v3", "handle-pull-v3", "lever-pull-v3", "pick-place-wall-v3", "pick-out-of-hole-v3",
    "pick-place-v3", "plate-slide-v3", "plate-slide-side-v3", "plate-slide-back-v3",
    "plate-slide-back-side-v3", "peg-insert-side-v3", "peg-unplug-side-v3", "soccer-v3", "stick-push-v3",
    "stick-pull-v3", "push-v3", "push-wall-v3", "push-back-v3", "reach-v3", "reach-wall-v3",
    "shelf-place-v3", "sweep-into-v3", "sweep-v3", "window-open-v3", "window-close-v3",
)  # fmt: skip


# The frames a point cloud can be in (`envs.observations`).
CLOUD_FRAMES = ("world", "camera")


@dataclass(frozen=True)
class Suite:
    """One environment suite: what the pipeline needs to know to make demos of its tasks and evaluate them."""

    name: str
    tasks: tuple[str, ...]
    section: str
    """params.yaml section of its demo settings: `demos` itself, or a section whose keys (shared, then
    `<section>.<task>`) go on top of `demos` for its tasks."""
    env: str
    """`module:Class` of its environment, a `MujocoEnv` built as Class(task, **demo settings)."""
    expert: str
    """`module:function` making its demonstrator: function(env, expert settings or None) -> expert."""
    scored_at_last_step: bool
    """Episode semantics. True: an episode runs the suite's own `episode_length` and scores its last
    step (DP3's Adroit protocol); False: it stops at the first success, within `evaluate.episode_length`."""
    dims: Mapping[str, Mapping]
    """task (or `*` for every task) -> sizes of `action` and `state`, and `agent_pos`: proprio form ->
    size (the first form is the default; `demos.proprio` picks one). What a demo store and a policy for
    the task must have, checked before any environment exists."""
    expert_settings: str | None = None
    """`module:Class` of the settings dataclass its expert takes (`<section>.<task>.expert`), checked
    with params.yaml; None: the expert takes none."""
    demos_stage: str = "demos"
    """The dvc.yaml stage group that makes its demos (`<stage>@<task>`)."""
    start_difficulty: Mapping[str, str] = field(default_factory=dict)
    """task -> what the environment's `start_difficulty()` measures; the demos stage reports how the
    kept demos' starts compare with the failed and the evaluation ones (empty: not measured)."""
    cameras: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    """task (or `*` for every task) -> the names of the cameras its model has, which `demos.camera` may
    name (checked with params.yaml, against the simulator's models by the suite's tests); empty: the
    suite lists none, and only its environment checks the name, when it is built."""

    def proprio_forms(self, task: str) -> tuple[str, ...]:
        return tuple(self._dims(task)["agent_pos"])

    def camera_names(self, task: str) -> tuple[str, ...] | None:
        """The cameras of the task's model, None if the suite does not list them."""
        return self.cameras.get(task) or self.cameras.get("*")

    def array_shapes(
        self, task: str, image_size: int, n_points: int, proprio: str | None = None
    ) -> dict[str, tuple[int, ...]]:
        """Per-step shapes of the task's observations and actions, as environments and stores hold them."""
        dims = self._dims(task)
        agent_pos = dims["agent_pos"][proprio or self.proprio_forms(task)[0]]
        return {
            "action": (dims["action"],),
            "agent_pos": (agent_pos,),
            "state": (dims["state"],),
            "image": (image_size, image_size, 3),
            "point_cloud": (n_points, 3),
        }

    def _dims(self, task: str) -> Mapping:
        return self.dims.get(task) or self.dims["*"]

    def make_env(self, task: str, **settings):
        return resolve(self.env)(task, **settings)

    def make_expert(self, env, settings: dict | None):
        return resolve(self.expert)(env, settings)


SUITES: dict[str, Suite] = {
    "metaworld": Suite(
        "metaworld", METAWORLD_TASKS, "demos", "densepolicy.envs.metaworld:MetaWorldEnv",
        "densepolicy.experts:scripted_expert", scored_at_last_step=False,
        dims={"*": {"action": 4, "agent_pos": {"hand_gripper": 4, "hand_fingers": 9}, "state": 39}},
        cameras={"*": ("topview", "corner", "corner2", "corner3", "corner4", "behindGripper", "gripperPOV")},
    ),
    "adroit": Suite(
        "adroit", ("adroit-door", "adroit-pen"), "adroit", "densepolicy.envs.adroit:AdroitEnv",
        "densepolicy.experts.adroit:make_adroit_expert", scored_at_last_step=True, demos_stage="adroit_demos",
        expert_settings="densepolicy.experts.settings:AdroitExpertSettings",
        dims={"adroit-door": {"action": 28, "agent_pos": {"hand_joints": 24}, "state": 39},
              "adroit-pen": {"action": 24, "agent_pos": {"hand_joints": 24}, "state": 45}},
        start_difficulty={
            "adroit-door": "distance from the palm to the handle at the start (m)",
            "adroit-pen": "rotation from the pen's axis to the target's at the start (degrees)",
        },
        # Door's `top` is the camera DP3 adds (envs/adroit.py).
        cameras={"adroit-door": ("fixed", "vil_camera", "top"),
                 "adroit-pen": ("fixed", "vil_camera", "view_1", "view_2", "view_3", "view_4", "view_5")},
    ),
}  # fmt: skip


def all_tasks() -> tuple[str, ...]:
    return tuple(task for suite in SUITES.values() for task in suite.tasks)


def suite_of(task: str) -> Suite:
    for suite in SUITES.values():
        if task in suite.tasks:
            return suite
    examples = ", ".join(f"{suite.tasks[0]} ({name})" for name, suite in SUITES.items())
    raise ValueError(f"task: unknown task {task!r}; expected a task of one of the suites, e.g. {examples}")


def check_task(task: str) -> str:
    suite_of(task)
    return task


def make_env(task: str, **settings):
    """The environment of any task; every suite shares reset/step/observe/close and the settings' names."""
    return suite_of(task).make_env(task, **settings)


__all__ = ["CLOUD_FRAMES", "METAWORLD_TASKS", "SUITES", "Suite", "all_tasks", "check_task", "make_env", "suite_of"]
