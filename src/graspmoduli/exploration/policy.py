"""A permutation-aware actor-critic for the touch environment (stable-baselines3 policy class).

The environment's observation is D blocks of F per-candidate features (4 for the shape task, 6 for the grasp
task) plus 2 global ones. A plain MLP
would have to learn D separate "look at block k → score action k" mappings. Here one small network
scores every candidate from its own features, its fixed approach direction u_k (a buffer: the
environment's candidate directions) and the global features; the D scores are the action logits. The
critic mean-pools the per-candidate hidden features. Same scorer for every k, so whatever rule it learns
(e.g. max-variance, or something better) applies to all candidates alike.

Use with ``PPO(CandidateScorerPolicy, env, policy_kwargs={"n_directions": D, "per_candidate": F})``;
``PPO.load`` finds the class by its import path.
"""

from __future__ import annotations

import torch
from stable_baselines3.common.policies import ActorCriticPolicy
from torch import nn

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.exploration.explorer import candidate_directions

__all__ = ["CandidateScorer", "CandidateScorerPolicy"]

_GLOBAL = 2


class CandidateScorer(nn.Module):
    """``features (B, F·D+2)`` → ``(logits (B, D), value latent (B, hidden))``; F = ``per_candidate`` features
    per candidate (4 for the shape task, 6 for the grasp task)."""

    def __init__(self, n_directions: int, hidden: int = 64, per_candidate: int = 4) -> None:
        super().__init__()
        self.n, self.per = int(n_directions), int(per_candidate)
        self.register_buffer("dirs", torch.as_tensor(candidate_directions(self.n), dtype=torch.float32))
        d_in = self.per + 3 + _GLOBAL
        self.body = nn.Sequential(nn.Linear(d_in, hidden), nn.Tanh(), nn.Linear(hidden, hidden), nn.Tanh())
        self.score = nn.Linear(hidden, 1)
        self.critic = nn.Sequential(nn.Linear(hidden + _GLOBAL, hidden), nn.Tanh())
        self.latent_dim_pi = self.n
        self.latent_dim_vf = hidden

    def _hidden(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        B = x.shape[0]
        per = x[:, : self.per * self.n].reshape(B, self.n, self.per)
        g = x[:, self.per * self.n :]
        inp = torch.cat([per, self.dirs.expand(B, -1, -1), g[:, None, :].expand(-1, self.n, -1)], dim=-1)
        return self.body(inp), g

    def forward_actor(self, x: torch.Tensor) -> torch.Tensor:
        h, _ = self._hidden(x)
        return self.score(h).squeeze(-1)

    def forward_critic(self, x: torch.Tensor) -> torch.Tensor:
        h, g = self._hidden(x)
        return self.critic(torch.cat([h.mean(dim=1), g], dim=-1))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h, g = self._hidden(x)
        return self.score(h).squeeze(-1), self.critic(torch.cat([h.mean(dim=1), g], dim=-1))


class CandidateScorerPolicy(ActorCriticPolicy):
    """:class:`ActorCriticPolicy` whose action logits are the :class:`CandidateScorer`'s scores."""

    def __init__(self, *args, n_directions: int = 48, hidden: int = 64, per_candidate: int = 4, **kwargs) -> None:
        self._n_directions, self._hidden, self._per = int(n_directions), int(hidden), int(per_candidate)
        super().__init__(*args, **kwargs)

    def _build_mlp_extractor(self) -> None:
        size = int(self.observation_space.shape[0])
        if size != self._per * self._n_directions + _GLOBAL:
            raise InvalidArgumentError(
                f"the observation has {size} values; {self._n_directions} candidates x {self._per} features + "
                f"{_GLOBAL} needs {self._per * self._n_directions + _GLOBAL} (per_candidate is 4 for the shape task, "
                "6 for the grasp task; n_directions the environment's)")
        self.mlp_extractor = CandidateScorer(self._n_directions, self._hidden, self._per)

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        self.action_net = nn.Identity()  # the scorer's outputs are the logits
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)

    def _get_constructor_parameters(self) -> dict:
        data = super()._get_constructor_parameters()
        data.update(n_directions=self._n_directions, hidden=self._hidden, per_candidate=self._per)
        return data
