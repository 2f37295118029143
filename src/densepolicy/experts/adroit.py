"""Planning experts for Adroit Door and Pen: they stand in for the paper's VRL3 agents (whose
checkpoints are only distributed outside the package registries).

Door: a scripted approach (inverse kinematics puts the palm in front of the handle, fingers open,
the arm servoed there over `approach_steps`), then MPPI on the cost
    |palm - handle| + 5 (1.57 - hinge)^2 + 0.5 max(0, 1 - latch)^2
(reach the handle, turn the latch, swing the door fully open). MPPI alone from the start pose
failed in the feasibility prototype this design comes from (not rerun here).
Pen: MPPI alone on
    -cos(pen axis, target axis) + 2 d + 20 max(0, d - 0.02) + 100 [pen centre below 0.075 m],
    d = |pen centre - target position|
(a steep distance term everywhere resists the rotation; without the kink at 2 cm the planner flings
the pen into the right orientation and loses it beyond its 30-step horizon. Measured on demo starts
0-6 without the kink: 2 successes, 4 drops; with it, on the four that had dropped: 1 success, 2
drops). Large rotations (over about 100 degrees) still mostly fail: the demos keep only successes,
and the demos stage reports the bias that introduces.

Both are deterministic given (episode start, seed): the planner's noise comes from one generator
seeded per episode, and mujoco.rollout's results do not depend on how its threads split the work.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ..envs.adroit import PEN_DROP_Z, AdroitEnv
from ..fields import build
from .mppi import MPPI
from .settings import AdroitExpertSettings

DOOR_ARM_JOINTS = ("ARTz", "ARRx", "ARRy", "ARRz")
# Beyond this distance from its target position the pen is leaving the palm: a drop, a few steps later.
PEN_HOLD_RADIUS = 0.02


def hold_ctrl(model: mujoco.MjModel, qpos: np.ndarray) -> np.ndarray:
    """Controls whose actuator forces vanish at `qpos`: the set points that hold it (affine position servos)."""
    joints = model.actuator_trnid[:, 0]
    q = qpos[model.jnt_qposadr[joints]]
    return -(model.actuator_biasprm[:, 0] + model.actuator_biasprm[:, 1] * q) / model.actuator_gainprm[:, 0]


def door_pregrasp_qpos(env: AdroitEnv, palm_offset: np.ndarray) -> np.ndarray:
    """Joint angles with the palm at handle + palm_offset (arm joints only), fingers straight."""
    # dm_control loads a GL library of its own, which must come after triton (runtime.setup(gl=True)
    # loads triton first, see there): imported here, once an environment, hence that set-up, exists.
    from dm_control.mujoco import Physics, wrapper
    from dm_control.utils.inverse_kinematics import qpos_from_site_pose

    model, data = env.model, env.data
    physics = Physics.from_model(wrapper.MjModel(model))
    physics.data.qpos[:] = data.qpos
    target = data.site_xpos[env.env.handle_site_id] + palm_offset
    solution = qpos_from_site_pose(physics, "S_grasp", target_pos=target, joint_names=list(DOOR_ARM_JOINTS))
    if not solution.success:
        raise RuntimeError(
            f"door pre-grasp: inverse kinematics did not reach {target.round(3).tolist()} "
            f"(error {solution.err_norm:.3g})"
        )
    qpos = solution.qpos.copy()
    hand = model.actuator_trnid[len(DOOR_ARM_JOINTS) :, 0]
    qpos[model.jnt_qposadr[hand]] = np.clip(0.0, model.jnt_range[hand, 0], model.jnt_range[hand, 1])
    return qpos


def make_adroit_expert(env: AdroitEnv, settings: dict | None) -> AdroitExpert:
    """The `Suite.expert` factory of Adroit: settings checked, then the expert."""
    return AdroitExpert(env, build(AdroitExpertSettings, settings, f"adroit.{env.task}.expert"))


class AdroitExpert:
    """expert.reset() after env.reset, then expert() -> the normalised action for the current state."""

    def __init__(self, env: AdroitEnv, settings: AdroitExpertSettings):
        self.env, self.approach_steps = env, settings.approach_steps
        self.palm_offset, self.config = np.asarray(settings.palm_offset, dtype=np.float64), settings.planner
        model, sensor = env.model, env.sensor
        if env.task == "adroit-door":
            hinge = env.env.door_hinge_addrs
            latch = model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "latch")]

            def cost(sensordata, qpos, actions):
                reach = np.linalg.norm(
                    sensordata[..., sensor["S_grasp"]] - sensordata[..., sensor["S_handle"]], axis=-1
                )
                open_door = 5.0 * (1.57 - qpos[..., hinge]) ** 2
                turn_latch = 0.5 * np.clip(1.0 - qpos[..., latch], 0.0, None) ** 2
                return (reach + open_door + turn_latch).sum(1)
        else:

            def cost(sensordata, qpos, actions):
                top, bottom = sensordata[..., sensor["object_top"]], sensordata[..., sensor["object_bottom"]]
                axis = top - bottom
                alignment = axis @ self.target_axis / np.linalg.norm(axis, axis=-1)
                centre = (top + bottom) / 2
                distance = np.linalg.norm(centre - sensordata[..., sensor["eps_ball"]], axis=-1)
                leaving = np.clip(distance - PEN_HOLD_RADIUS, 0.0, None)
                dropped = centre[..., 2] < PEN_DROP_Z
                return (-alignment + 2.0 * distance + 20.0 * leaving + 100.0 * dropped).sum(1)

        self.cost = cost
        self.planner = None

    def reset(self) -> None:
        env, data = self.env, self.env.data
        self.steps = 0
        # Seeded by the episode's start: the same demo episode gets the same plan in any process.
        rng = np.random.default_rng(env.episode_seed)
        self.planner = MPPI(env.model, self.cost, env.action_to_ctrl, env.frame_skip, self.config, rng)
        if env.task == "adroit-door":
            self.start, self.pregrasp = data.qpos.copy(), door_pregrasp_qpos(env, self.palm_offset)
        else:
            target = env.pen_axes()[1]
            self.target_axis = target / np.linalg.norm(target)
            self.planner.reset(env.ctrl_to_action(hold_ctrl(env.model, data.qpos)))

    def __call__(self) -> np.ndarray:
        if self.planner is None:
            raise RuntimeError("expert: call reset() after each env.reset")
        env = self.env
        self.steps += 1
        if env.task == "adroit-door" and self.steps <= self.approach_steps:
            # Servo set points move to the pre-grasp pose over 70% of the approach, then hold it.
            progress = min(1.0, self.steps / (0.7 * self.approach_steps))
            action = env.ctrl_to_action(hold_ctrl(env.model, self.start + progress * (self.pregrasp - self.start)))
            if self.steps == self.approach_steps:
                self.planner.reset(action)
            return action.astype(np.float32)
        return self.planner(env.data).astype(np.float32)
