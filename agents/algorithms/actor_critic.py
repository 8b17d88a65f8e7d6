"""What TD3 and SAC share beyond the off-policy loop (:mod:`agents.algorithms.off_policy`).

Both act with a registered actor network on one Gymnasium env wrapped by the smoothing methods,
store transitions with the methods' buffer fields (and the previous observation they need) in a
replay buffer, and add the methods' loss terms to their own; :class:`ActorCriticAgent` does all
of that once.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch

from agents.algorithms.buffer import ReplayBuffer
from agents.algorithms.envs import (
    apply_methods,
    check_action_space,
    check_single_env,
    float_observations,
    normalised_actions,
)
from agents.algorithms.off_policy import OffPolicyAgent
from agents.networks.actors import build_actor

__all__ = ["ActorCriticAgent"]


class ActorCriticAgent(OffPolicyAgent):
    """What TD3 and SAC share beyond the loop: the env stack with the smoothing methods, the
    actor built from the registry (and the methods' ``make_actor``), a replay buffer with the
    methods' fields and the previous observation they need, and the methods' loss terms.
    """

    algo: ClassVar[str] = ""
    methods: list[Any]
    action_space: Any
    actor_name: str
    actor_options: dict[str, Any]

    def _setup(self, env: gym.Env, actor: Any, actor_options: Mapping[str, Any] | None,
               seed: int, methods: Sequence[Any], device: str | torch.device) -> None:
        """Check the methods, wrap the env, build the actor (seeded) and the loop's state
        before the critic (sets everything but ``critic``, ``buffer`` and the optimizers)."""
        self._init_common(actor, actor_options, seed, methods, device)
        check_single_env(env, self.algo.upper())
        env = apply_methods(env, self.methods, training=True)
        #: the env's own action space (the agent acts in [-1, 1], RescaleAction maps onto it)
        self.action_space = check_action_space(env, getattr(env.spec, "id", "env"))
        self._base_env = float_observations(env)
        self.env = normalised_actions(self._base_env)
        self.obs_dim = int(self.env.observation_space.shape[0])
        self.act_dim = int(self.env.action_space.shape[0])
        torch.manual_seed(self.seed)
        self.actor = build_actor(actor, self.obs_dim, self.act_dim, self.actor_options,
                                 self.methods).to(self.device)

    def _make_buffer(self) -> None:
        """The replay buffer with the methods' fields, and the random streams (after every
        network exists: the seed's torch stream has built them)."""
        fields_ = frozenset().union(*(m.buffer_fields() for m in self.methods))
        self.buffer = ReplayBuffer(self.config.buffer_size, self.obs_dim, self.act_dim, fields_)
        self.gen = torch.Generator().manual_seed(self.seed)  # sampling + update noise
        self.rng = np.random.default_rng(self.seed)  # random + exploration actions
        self._init_loop()
        self.prev_obs: np.ndarray | None = None  # the one before obs (= obs at an episode start)

    def _begin_episode(self, info: Mapping[str, Any]) -> None:
        self.prev_obs = self.obs

    def _advance(self, next_obs: np.ndarray, info: Mapping[str, Any]) -> None:
        self.prev_obs, self.obs = self.obs, next_obs

    def _store(self, action: np.ndarray, reward: float, terminated: bool,
               next_obs: np.ndarray) -> None:
        """The transition, with the previous observation for the methods' buffer fields."""
        self.buffer.add(self.obs, action, reward, terminated, next_obs, self.prev_obs)

    def _gradient_steps(self, n_steps: int) -> int:
        """``gradient_steps`` updates per ``train_freq`` env steps (fewer in a short last one)."""
        return n_steps * self.config.gradient_steps // self.config.train_freq

    def _episode_state(self) -> dict[str, Any]:
        return {"prev_obs": None if self.prev_obs is None else np.asarray(self.prev_obs).tolist()}

    def _load_episode_state(self, state: Mapping[str, Any]) -> None:
        prev = state.get("prev_obs", state["obs"])
        self.prev_obs = None if prev is None else np.asarray(prev, np.float32)
