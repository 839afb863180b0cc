"""One observation encoder for SAC's actor and critics, trained by the critic loss only (DrQ / SAC-AE style).

With ``shared_critic_encoder=True`` (:class:`~sb3_gasil.policies.sac.PointCloudPolicy`) the online critic owns
one :class:`SharedEncoder`; the actor reads its features detached (its loss never reaches the encoder)
and the target critic owns its own copy, which SB3's Polyak update of ``critic -> critic_target`` turns
into the exponential moving average of the online encoder. Unlike SB3's ``share_features_extractor=True``
(one extractor, encoded again on every call, trained by the actor's loss only and frozen for the critic),
here the critic trains the encoder and each observation batch is encoded once per SAC update.

How "once per update" is reached without forking SB3's ``SAC.train``: the encoder memoises its outputs.
SB3's update calls, in this order (``s`` the batch's observations, ``s'`` the next ones):

1. ``actor.action_log_prob(s)``: miss; ``s`` is encoded *with* its graph, kept, and handed to the actor detached;
2. ``actor.action_log_prob(s')`` under ``no_grad``: miss; encoded without a graph;
3. ``critic_target(s', a')``: the target's own encoder, which keeps nothing (it is called once);
4. ``critic(s, a)``: hit; the features of (1) *with* their graph, so the critic loss trains the encoder;
5. ``critic.optimizer.step()``: a hook marks the kept features as one critic step old;
6. ``critic(s, pi(s))`` for the actor's loss: hit; the features of (1), detached. The actor's Q is thus
   taken on the same features its action came from (those before the critic's step), as its action
   already is in SB3's order; the Q-networks themselves are the stepped ones;
7. ``actor.optimizer.step()``: a hook forgets everything kept: the update is over.

An entry is keyed on the identity and version counter of each observation tensor (and keeps a strong
reference to them, so that an id cannot be reused while the entry lives) and is valid only while the
encoder's parameters and buffers have the version counters they had when it was computed (or, after
step 5, right after that step). Anything else that changes them (a ``load_state_dict``, a progressive
head's alpha, an optimizer other than the critic's) makes every entry stale, and a stale entry is
recomputed. Nothing is kept in eval mode (SB3's ``predict`` sets it: rollouts and evaluations always
encode afresh), by the target encoder, or past :data:`MAX_ENTRIES` entries. A caller outside the update
(a behaviour-cloning term on expert observations, say) passes tensors of its own and so misses.

With ``next_action_from_target=True`` (:class:`~sb3_gasil.policies.sac.PointCloudPolicy`'s
``next_action_from_target_encoder``) step 2 reads the *target* encoder instead: ``s'`` is encoded once, by
the target encoder, and the features handed to the actor for ``a'`` are those step 3 then reuses for the
target Q (the target keeps them for that one call). The actor then picks ``a'`` on the Polyak average of the
features it was trained on, not on the features themselves: one backbone pass fewer per update, and a
change of the learner (off by default).

With :meth:`SharedEncoder.delegate_to` (:class:`~sb3_gasil.policies.sac.PointCloudPolicy`'s
``target_q_on_online_encoder``) step 3 reads the *online* encoder instead, as DrQ-v2 does: the target Q is
taken on the online encoder's features of ``s'`` (without a graph), which are those step 2 already computed
for ``a'``. ``s'`` is then encoded once, by the online encoder, and the target's encoder copy, still
Polyak-averaged, goes unused; only the target's Q-networks are the moving average (off by default).

One caller may train the encoder through the actor: inside :meth:`SharedEncoder.actor_gradients` the
actor's features are encoded afresh *with* their graph and nothing is kept, so that a loss on the actor's
output (the behaviour-cloning term's ``encoder_coef``, :mod:`sb3_gasil.adversarial.bc_term`) reaches the encoder.

Why this hook rather than an override of ``train``: SB3's update order is the contract, every
caller keeps the semantics it would have without a cache (features fresh for the current parameters,
except step 6's documented reuse), and the cache's lifetime is tied to the two optimizer steps that
bound an update, so that SAC, GAILSAC and their subclasses all get it without a line of their own.
"""

from __future__ import annotations

import contextlib
import weakref
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, Optional

import torch as th
from gymnasium import spaces
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

#: most observation batches a memoising encoder keeps at once (an SAC update needs two: s and s')
MAX_ENTRIES = 4


def _obs_tensors(obs: Any) -> tuple[th.Tensor, ...]:
    if isinstance(obs, dict):
        return tuple(obs[key] for key in sorted(obs))
    return (obs,)


@dataclass
class _Entry:
    """Features of one observation batch, and what they were computed from."""

    obs_refs: tuple[th.Tensor, ...]  # strong references: their ids cannot be reused while kept
    obs_versions: tuple[int, ...]
    param_versions: tuple[int, ...]
    features: th.Tensor
    has_graph: bool
    behind_critic_step: bool = False
    graph_used: bool = False


class SharedEncoder(BaseFeaturesExtractor):
    """A features extractor that remembers its outputs within one SAC update (see the module's docstring).

    Preprocessing (SB3's ``preprocess_obs``) happens here, on the raw observations: the memo is keyed on
    the tensors the algorithm passes, before preprocessing makes new ones.

    :param observation_space: the observation space
    :param extractor: the network (e.g. a :class:`~sb3_gasil.policies.torch_layers.PointCloudExtractor`)
    :param normalize_images: SB3's ``normalize_images``
    """

    def __init__(self, observation_space: spaces.Space, extractor: BaseFeaturesExtractor,
                 normalize_images: bool = True) -> None:
        super().__init__(observation_space, features_dim=extractor.features_dim)
        self.extractor = extractor
        self.normalize_images = normalize_images
        #: set by the policy on the online critic's encoder only
        self.memoise = False
        self._entries: dict[tuple[int, ...], _Entry] = {}
        self._versions_before_step: Optional[tuple[int, ...]] = None
        self._actor_gradients = False
        #: on the target's encoder: the features of s' handed to the actor, kept for the target critic's call
        self._handed: Optional[_Entry] = None
        #: on the online encoder: the target's encoder, which encodes s' for the actor (:meth:`read_next_from`)
        self._target: Optional[SharedEncoder] = None
        #: on the target's encoder: the online encoder, which encodes s' for the target Q (:meth:`delegate_to`)
        self._online: Optional[SharedEncoder] = None

    # --- the network --------------------------------------------------------------
    def forward(self, observations: Any) -> th.Tensor:  # type: ignore[override]
        """Features of already preprocessed observations (no memo)."""
        return self.extractor(observations)

    def _encode(self, obs: Any) -> th.Tensor:
        return self.extractor(preprocess_obs(obs, self._observation_space, normalize_images=self.normalize_images))

    def _param_versions(self) -> tuple[int, ...]:
        return tuple(t._version for t in (*self.parameters(), *self.buffers()))

    # --- the memo -----------------------------------------------------------------
    @property
    def next_action_from_target(self) -> bool:
        """Whether the actor's features of s' (under ``no_grad``, in an update) come from the target's encoder."""
        return self._target is not None

    def read_next_from(self, target: Optional[SharedEncoder]) -> None:
        """Hand the actor's no-grad features of s' from ``target`` (the target critic's encoder), or, with
        ``None``, from this encoder (see the module's docstring)."""
        object.__setattr__(self, "_target", target)  # not a submodule: its parameters stay out of this one's

    @property
    def delegates(self) -> bool:
        """On the target's encoder: whether the target Q's features come from the online encoder."""
        return self._online is not None

    def delegate_to(self, online: Optional[SharedEncoder]) -> None:
        """On the target's encoder: take the target Q's features from ``online`` (the online critic's
        encoder, without a graph), or, with ``None``, from this encoder (see the module's docstring)."""
        if online is self:
            raise ValueError("delegate_to: the target's encoder cannot delegate to itself")
        object.__setattr__(self, "_online", online)  # not a submodule: its parameters stay out of this one's

    def features_for_target(self, obs: Any) -> th.Tensor:
        """On the online encoder: features of ``obs`` without a graph for the target Q. Within an update they are
        the kept features the actor's ``a'`` came from (encoded afresh when none are kept for the current
        parameters)."""
        if self._active():
            _, entry = self._lookup(obs)
            if entry is not None and not entry.behind_critic_step:
                return entry.features.detach()
        with th.no_grad():
            return self._encode(obs)

    def _hand_over(self, obs: Any) -> th.Tensor:
        """On the target's encoder: encode s' without a graph and keep the features for the target critic's call."""
        with th.no_grad():
            features = self._encode(obs)
        tensors = _obs_tensors(obs)
        self._handed = _Entry(tensors, tuple(t._version for t in tensors), self._param_versions(), features, has_graph=False)
        return features

    def _take_handed(self, obs: Any) -> Optional[th.Tensor]:
        """The features handed over for exactly these observation tensors and parameters, once; else ``None``."""
        entry, self._handed = self._handed, None
        if entry is None:
            return None
        tensors = _obs_tensors(obs)
        if (tuple(map(id, tensors)) != tuple(map(id, entry.obs_refs)) or entry.obs_versions != tuple(t._version for t in tensors)
                or entry.param_versions != self._param_versions()):
            return None
        return entry.features

    @property
    def n_entries(self) -> int:
        """Observation batches kept now."""
        return len(self._entries)

    def clear(self) -> None:
        """Forget every kept output (the end of an update)."""
        self._entries.clear()
        self._versions_before_step = None

    def _lookup(self, obs: Any) -> tuple[tuple[int, ...], Optional[_Entry]]:
        tensors = _obs_tensors(obs)
        key = tuple(id(t) for t in tensors)
        entry = self._entries.get(key)
        if entry is None:
            return key, None
        if entry.obs_versions != tuple(t._version for t in tensors) or entry.param_versions != self._param_versions():
            del self._entries[key]
            return key, None
        return key, entry

    def _store(self, key: tuple[int, ...], obs: Any, features: th.Tensor) -> _Entry:
        tensors = _obs_tensors(obs)
        entry = _Entry(tensors, tuple(t._version for t in tensors), self._param_versions(), features,
                       has_graph=features.requires_grad)
        if entry.has_graph:
            # A backward through these features frees their graph: a later critic call on the same
            # batch and parameters then needs a fresh one. The hook holds the entry weakly: a strong
            # reference would make a cycle (entry -> features -> hook -> entry) that only Python's cycle
            # collector frees, and with it the graph's saved activations of a batch no backward ever ran
            # through (the actor's call on a BC term's expert batch: tens of MB per update on point clouds).
            ref = weakref.ref(entry)
            features.register_hook(lambda grad: _mark_used(ref, grad))
        while len(self._entries) >= MAX_ENTRIES:
            del self._entries[next(iter(self._entries))]
        self._entries[key] = entry
        return entry

    def _active(self) -> bool:
        return self.memoise and self.training

    @contextlib.contextmanager
    def actor_gradients(self) -> Iterator[None]:
        """Within it, the actor's features are encoded afresh with their graph and kept nowhere: a loss on the
        actor's output then trains the encoder (its gradient lands on the encoder's parameters, which only
        the critic's optimizer steps)."""
        before, self._actor_gradients = self._actor_gradients, True
        try:
            yield
        finally:
            self._actor_gradients = before

    def actor_features(self, obs: Any) -> th.Tensor:
        """Features for the actor: detached, so never a path for the actor's loss into the encoder (except
        inside :meth:`actor_gradients`)."""
        if self._actor_gradients:
            return self._encode(obs)
        if not self._active():
            with th.no_grad():
                return self._encode(obs)
        key, entry = self._lookup(obs)
        target = self._target
        if entry is None and target is not None and not th.is_grad_enabled():
            return target._hand_over(obs)  # s', for a': the target critic's call on it reuses these features
        if entry is None:
            # Computed with its graph when gradients are on: the critic's call on the same batch reuses it.
            entry = self._store(key, obs, self._encode(obs))
        return entry.features.detach()

    def critic_features(self, obs: Any) -> th.Tensor:
        """Features for the online critic: with their graph (the critic loss trains the encoder), except
        on a batch encoded before the critic's last optimizer step (the actor loss's call): detached. On the
        target's encoder, the features of s' handed to the actor when these are the same tensors, or, when it
        delegates, the online encoder's features without a graph."""
        if self._online is not None:
            return self._online.features_for_target(obs)
        if self._handed is not None:
            handed = self._take_handed(obs)
            if handed is not None:
                return handed
        if not self._active():
            return self._encode(obs)
        key, entry = self._lookup(obs)
        if entry is not None and entry.behind_critic_step:
            return entry.features.detach()
        wants_graph = th.is_grad_enabled()
        if entry is not None and (entry.has_graph and not entry.graph_used or not wants_graph):
            return entry.features if wants_graph else entry.features.detach()
        return self._store(key, obs, self._encode(obs)).features

    # --- optimizer hooks (attached by the policy) ---------------------------------------
    def before_critic_step(self, *_: Any) -> None:
        self._versions_before_step = self._param_versions()

    def after_critic_step(self, *_: Any) -> None:
        """The entries computed with the parameters just stepped are kept, one critic step old; older ones go."""
        before, self._versions_before_step = self._versions_before_step, None
        now = self._param_versions()
        for key, entry in list(self._entries.items()):
            if before is not None and entry.param_versions == before and not entry.behind_critic_step:
                entry.param_versions = now
                entry.behind_critic_step = True
            else:
                del self._entries[key]

    def after_actor_step(self, *_: Any) -> None:
        self.clear()
        if self._target is not None:
            self._target._handed = None

    def attach(self, critic_optimizer: th.optim.Optimizer, actor_optimizer: th.optim.Optimizer) -> None:
        """Memoise, bounded by the two optimizer steps of an SAC update."""
        self.memoise = True
        critic_optimizer.register_step_pre_hook(self.before_critic_step)
        critic_optimizer.register_step_post_hook(self.after_critic_step)
        actor_optimizer.register_step_post_hook(self.after_actor_step)

    def train(self, mode: bool = True) -> SharedEncoder:
        if mode != self.training:
            self.clear()
        return super().train(mode)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_entries"] = {}
        state["_handed"] = None
        return state


def _mark_used(ref: weakref.ReferenceType[_Entry], grad: th.Tensor) -> th.Tensor:
    entry = ref()
    if entry is not None:
        entry.graph_used = True
    return grad


class SharedEncoderView(BaseFeaturesExtractor):
    """The actor's handle on the critic's encoder: no parameters of its own, so the actor's
    optimizer (built on ``actor.parameters()``) holds none of the encoder's.

    :param encoder: the online critic's encoder
    """

    def __init__(self, encoder: SharedEncoder) -> None:
        super().__init__(encoder._observation_space, features_dim=encoder.features_dim)
        object.__setattr__(self, "encoder", encoder)  # not a submodule: not in parameters() nor state_dict()

    encoder: SharedEncoder

    def forward(self, obs: Any) -> th.Tensor:
        """Detached features of raw observations."""
        return self.encoder.actor_features(obs)
