"""Demonstrators: MetaWorld's scripted policies and the planning experts for Adroit.

An expert is built for one environment; `reset()` after each `env.reset`, then `expert()` gives the
action for the environment's current state.
"""

from __future__ import annotations

from ..envs import AdroitEnv, MetaWorldEnv


class ScriptedExpert:
    """MetaWorld's own hand-written policy for the task."""

    def __init__(self, env: MetaWorldEnv):
        self.env = env

    def reset(self) -> None:
        pass

    def __call__(self):
        return self.env.expert_action()


def make_expert(env: MetaWorldEnv | AdroitEnv, settings: dict | None = None):
    """settings: the Adroit expert's (params.yaml `adroit.<task>.expert`); MetaWorld's take none."""
    if isinstance(env, AdroitEnv):
        from .adroit import EXPERT_SETTINGS, AdroitExpert

        settings = settings or {}
        unknown = sorted(set(settings) - set(EXPERT_SETTINGS))
        if unknown or "planner" not in settings:
            raise ValueError(f"adroit.{env.task}.expert.{unknown[0] if unknown else 'planner'}: "
                             f"{'unknown setting' if unknown else 'missing'}; expected keys {', '.join(EXPERT_SETTINGS)}")
        return AdroitExpert(env, **settings)
    return ScriptedExpert(env)
