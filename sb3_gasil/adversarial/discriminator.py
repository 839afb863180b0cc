"""The GAIL discriminator D(s, a) and the reward it gives.

Label convention, stated once and carried by the name
:attr:`Discriminator.logits_generated_is_high`: D(s, a) = sigmoid(logit) is the
probability that (s, a) was *generated* by the policy. Training pushes D to 1 on
generated samples and to 0 on expert samples, so the reward

    r(s, a) = -log D(s, a) = softplus(-logit)

is high where the policy looks like the expert. It is computed from the logit
(never from a rounded probability), so it stays finite and exact for any logit.

``-log D`` is never negative, so in a task whose episodes end at success it pays
the policy to put success off. :data:`REWARD_FORMS` offers the usual alternatives:
``"logit"`` (``log(1 - D) - log D = -logit``, the AIRL form, negative away from
the expert) and ``"log_one_minus_d"`` (``log(1 - D)``, never positive).
"""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.preprocessing import get_flattened_obs_dim, preprocess_obs
from torch import nn
from torch.nn import functional as F

from sb3_gasil.common.spaces import PointCloudLayout, is_pointcloud_space
from sb3_gasil.common.type_aliases import TensorObs
from sb3_gasil.policies.torch_layers import FlatTokenBackbone, MaxPoolHead, PointCloudBackbone, ProgressiveHead

REWARD_FORMS = ("neg_log_d", "logit", "log_one_minus_d")


def reward_from_logits(logits: th.Tensor, form: str = "neg_log_d") -> th.Tensor:
    """The GAIL reward of D's logits (high logit = generated), in one of :data:`REWARD_FORMS`."""
    if form == "neg_log_d":
        return F.softplus(-logits)  # -log sigmoid(l)
    if form == "logit":
        return -logits  # log(1 - D) - log D
    if form == "log_one_minus_d":
        return -F.softplus(logits)  # log(1 - sigmoid(l))
    raise ValueError(f"reward form: expected one of {REWARD_FORMS}, got {form!r}")


def _mlp(in_dim: int, hidden: Sequence[int], out_dim: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for w in hidden:
        layers += [nn.Linear(in_dim, w), nn.ReLU()]
        in_dim = w
    layers.append(nn.Linear(in_dim, out_dim))
    return nn.Sequential(*layers)


def _checked_action_dims(dims: Optional[Sequence[int]], action_dim: int) -> Optional[tuple[int, ...]]:
    """``action_dims`` as a tuple, refused (naming it) unless distinct ints in ``[0, action_dim)``."""
    if dims is None:
        return None
    if isinstance(dims, (str, bytes)) or not isinstance(dims, Sequence):
        raise TypeError(f"action_dims: expected a list of action dimensions or None, got {dims!r}")
    out = tuple(dims)
    bad = [d for d in out if isinstance(d, bool) or not isinstance(d, (int, np.integer)) or not 0 <= d < action_dim]
    if bad:
        raise ValueError(f"action_dims: {bad} not dimensions of the {action_dim}-D action (0 to {action_dim - 1})")
    if len(set(out)) != len(out):
        raise ValueError(f"action_dims: {list(out)} names a dimension twice")
    return tuple(int(d) for d in out)


class Discriminator(nn.Module):
    """D(s, a) for point-cloud or flat observations.

    On the project's point-cloud layout it uses the K+2 PointNet backbone with
    the action fed to every point, then a max-pool head (Method I) or the
    progressive head (Method II). On a flat Box space it is an MLP on
    ``[obs, action]``, or, with ``flat_tokens > 0``, ``flat_tokens`` MLP branches
    whose outputs are pooled by the same heads (so the progressive head also runs
    on state observations).

    :param observation_space: the env's observation space
    :param action_space: the env's (Box) action space
    :param progressive: use the progressive head (alpha-blended max-pool and attention pooling)
    :param width: token width of the point-cloud backbone
    :param pointnet_hidden: hidden widths of each PointNet
    :param mlp_hidden: hidden widths of the MLP that maps features to the logit
    :param n_heads: attention heads of the progressive head
    :param flat_tokens: on flat observations, the number of token branches (0: a plain MLP)
    :param flat_hidden: hidden widths of each token branch
    :param flat_token_groups: on flat observations, disjoint ``[start, stop)`` ranges of the
        observation, one token each, plus one token for the action (instead of ``flat_tokens``
        branches that each see everything); see :class:`~sb3_gasil.policies.torch_layers.FlatTokenBackbone`
    :param action_dims: the action dimensions D sees (``None``: all of them; ``[]``: none, a state-only D). Leaving
        out a dimension the demonstrations hold at the box's edge (a gripper commanded at exactly -1 throughout,
        :class:`~sb3_gasil.common.guards.EdgeActionWarning`) keeps D from telling the tanh-squashed policy apart by
        that dimension alone
    :param warm_attention: with ``progressive``, train the attention branch on a loss of its own
        while alpha < 1, so that it is not blended in untrained (the paper's, and the authors',
        attention branch gets no gradient while alpha = 0)
    """

    logits_generated_is_high = True

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        progressive: bool = False,
        width: int = 192,
        pointnet_hidden: Sequence[int] = (64, 128),
        mlp_hidden: Sequence[int] = (256, 256),
        n_heads: int = 4,
        flat_tokens: int = 0,
        flat_hidden: Sequence[int] = (64,),
        flat_token_groups: Optional[Sequence[Sequence[int]]] = None,
        warm_attention: bool = False,
        action_dims: Optional[Sequence[int]] = None,
    ) -> None:
        super().__init__()
        self.observation_space = observation_space
        self.action_space = action_space
        self.action_dim = int(action_space.shape[0])
        self.action_dims = _checked_action_dims(action_dims, self.action_dim)
        seen = self.action_dim if self.action_dims is None else len(self.action_dims)
        # the index of the dimensions seen, on the module's device (not in the state_dict: the settings rebuild it)
        self.register_buffer("_action_index", th.as_tensor(self.action_dims or (), dtype=th.long), persistent=False)
        self.progressive = progressive
        self.is_pointcloud = is_pointcloud_space(observation_space)
        if self.is_pointcloud:
            layout = PointCloudLayout.from_space(observation_space)
            self.backbone: Optional[nn.Module] = PointCloudBackbone(
                layout, extra_dim=seen, width=width, pointnet_hidden=pointnet_hidden
            )
            self.head: nn.Module = ProgressiveHead(width, n_heads) if progressive else MaxPoolHead()
            feature_dim = width
        elif flat_tokens > 0 or flat_token_groups is not None:
            self.backbone = FlatTokenBackbone(
                get_flattened_obs_dim(observation_space), seen, flat_tokens, width, flat_hidden,
                groups=flat_token_groups,
            )
            self.head = ProgressiveHead(width, n_heads) if progressive else MaxPoolHead()
            feature_dim = width
        else:
            if progressive:
                raise ValueError(
                    "progressive=True needs the point-cloud observation layout (keys xyz, rgb, mask, state), "
                    f"or flat_tokens > 0 / flat_token_groups on flat observations; got {observation_space}"
                )
            self.backbone = None
            self.head = nn.Identity()
            feature_dim = get_flattened_obs_dim(observation_space) + seen
        self.mlp = _mlp(feature_dim, mlp_hidden, 1)
        if warm_attention and not progressive:
            raise ValueError("warm_attention=True trains the progressive head's attention branch: it needs progressive=True")
        self.warm_attention = warm_attention

    @property
    def alpha(self) -> float:
        """The progressive head's blend (0 = max-pool only); 0 for a non-progressive D."""
        return float(self.head.alpha) if isinstance(self.head, ProgressiveHead) else 0.0  # type: ignore[arg-type]

    def set_alpha(self, alpha: float) -> None:
        if isinstance(self.head, ProgressiveHead):
            self.head.set_alpha(alpha)

    def features(self, obs: TensorObs, actions: th.Tensor) -> th.Tensor:
        """The global feature before the logit MLP (the paper's Fig. 4 t-SNE input)."""
        obs = preprocess_obs(obs, self.observation_space, normalize_images=False)  # type: ignore[arg-type]
        actions = self._seen(actions)
        if self.backbone is not None:
            return self.head(self.backbone(obs, actions))  # type: ignore[arg-type]
        flat = th.flatten(obs, start_dim=1)  # type: ignore[arg-type]
        return th.cat([flat.float(), actions.float()], dim=1)

    def _seen(self, actions: th.Tensor) -> th.Tensor:
        """The action dimensions D sees (:attr:`action_dims`)."""
        if self.action_dims is None:
            return actions
        return actions.index_select(1, self._action_index)

    def forward(self, obs: TensorObs, actions: th.Tensor) -> th.Tensor:
        """Logits ``(B, 1)``; high means *generated*."""
        return self.mlp(self.features(obs, actions))

    def forward_with_attention_logits(self, obs: TensorObs, actions: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """The logits and, from the same tokens, the logits of the attention branch alone."""
        if not isinstance(self.head, ProgressiveHead) or self.backbone is None:
            raise TypeError("attention logits need the progressive head")
        obs = preprocess_obs(obs, self.observation_space, normalize_images=False)  # type: ignore[arg-type]
        tokens = self.backbone(obs, self._seen(actions))
        return self.mlp(self.head(tokens)), self.mlp(self.head.attention_pool(tokens))

    def reward(self, obs: TensorObs, actions: th.Tensor, form: str = "neg_log_d") -> th.Tensor:
        """``-log D(s, a)`` (or another of :data:`REWARD_FORMS`), shape ``(B, 1)``, computed stably from the logits."""
        return reward_from_logits(self.forward(obs, actions), form)

    @staticmethod
    def loss(logits_expert: th.Tensor, logits_generated: th.Tensor) -> th.Tensor:
        """Binary cross-entropy over a balanced batch: expert samples labelled 0, generated samples labelled 1."""
        expert_term = F.binary_cross_entropy_with_logits(logits_expert, th.zeros_like(logits_expert))
        generated_term = F.binary_cross_entropy_with_logits(logits_generated, th.ones_like(logits_generated))
        return 0.5 * (expert_term + generated_term)
