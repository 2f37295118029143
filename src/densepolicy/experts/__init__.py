"""Demonstrators: MetaWorld's scripted policies and the planning experts for Adroit.

An expert is built for one environment by its suite's factory (`Suite.expert`); `reset()` after
each `env.reset`, then `expert()` gives the action for the environment's current state.
"""

from __future__ import annotations


class ScriptedExpert:
    """MetaWorld's own hand-written policy for the task."""

    def __init__(self, env):
        self.env = env

    def reset(self) -> None:
        pass

    def __call__(self):
        return self.env.expert_action()


def scripted_expert(env, settings: dict | None) -> ScriptedExpert:
    """The MetaWorld suite's expert factory; it takes no settings (params.yaml is checked for that)."""
    return ScriptedExpert(env)
