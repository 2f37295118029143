"""Model-predictive path integral control (MPPI) on a MuJoCo simulator's true state.

Every call samples `samples` perturbations of a nominal plan of `horizon` environment steps, rolls
all of them out with `mujoco.rollout` from a copy of the simulator's full state (warm-start
included, so a prediction equals what `env.step` would do, bit for bit), scores them with a task
cost, and moves the plan to the exponentially weighted mean. Perturbations are drawn at knots every
`knot_every` steps and interpolated linearly, which keeps the controls smooth. The first action of
the plan is executed and the plan shifts by one step (receding horizon).
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np
from mujoco import rollout

from .settings import MPPIConfig

STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS


# cost(sensordata (K, H, nsensordata), qpos (K, H, nq), actions (K, H, Da)) -> (K,) total cost per rollout,
# everything sampled at the end of each environment step.
Cost = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


class MPPI:
    def __init__(
        self,
        model: mujoco.MjModel,
        cost: Cost,
        to_ctrl: Callable[[np.ndarray], np.ndarray],
        frame_skip: int,
        config: MPPIConfig,
        rng: np.random.Generator,
    ):
        self.model, self.cost, self.to_ctrl, self.frame_skip, self.config, self.rng = (
            model,
            cost,
            to_ctrl,
            frame_skip,
            config,
            rng,
        )
        self.datas = [mujoco.MjData(model) for _ in range(config.threads)]
        self.plan = np.zeros((config.horizon, model.nu))
        knots = np.arange(0, config.horizon + config.knot_every, config.knot_every)
        # (horizon, n_knots) linear-interpolation weights from knot values to every step.
        self.interpolation = np.stack(
            [np.interp(np.arange(config.horizon), knots, np.eye(len(knots))[i]) for i in range(len(knots))], 1
        )
        self.last_costs = None

    def reset(self, action: np.ndarray) -> None:
        """Start from a plan that holds `action` for the whole horizon."""
        self.plan[:] = action

    def rollout(self, data: mujoco.MjData, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(sensordata, qpos) at the end of every environment step of each action sequence (K, H, Da)."""
        state = np.empty(mujoco.mj_stateSize(self.model, STATE))
        mujoco.mj_getState(self.model, data, state, STATE)
        ctrl = np.repeat(self.to_ctrl(actions), self.frame_skip, axis=1)
        states, sensordata = rollout.rollout(
            self.model, self.datas, state[None], ctrl, initial_warmstart=data.qacc_warmstart[None].copy()
        )
        end_of_step = slice(self.frame_skip - 1, None, self.frame_skip)
        return sensordata[:, end_of_step], states[:, end_of_step, 1 : 1 + self.model.nq]

    def __call__(self, data: mujoco.MjData) -> np.ndarray:
        """One planning step from the simulator's current state -> the action to execute now."""
        cfg = self.config
        knot_noise = cfg.noise * self.rng.standard_normal((cfg.samples, self.interpolation.shape[1], self.model.nu))
        knot_noise[0] = 0.0
        actions = np.clip(self.plan + self.interpolation @ knot_noise, -1.0, 1.0)
        costs = self.cost(*self.rollout(data, actions), actions)
        # Costs relative to the batch's best, in units of the median's gap to it: a few rollouts with a
        # huge penalty (a dropped object) then do not flatten the weights of all the others.
        scaled = (costs - costs.min()) / max(np.median(costs) - costs.min(), 1e-9)
        weights = np.exp(-scaled / cfg.temperature)
        self.plan = np.tensordot(weights / weights.sum(), actions, axes=1)
        self.last_costs = costs
        action = self.plan[0].copy()
        self.plan = np.concatenate([self.plan[1:], self.plan[-1:]])
        return action
