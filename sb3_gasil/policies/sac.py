"""``"PointCloudPolicy"``: SAC's policy with the point-cloud extractor; LayerNorm critics as an option.

Importing :mod:`sb3_gasil` registers the alias on SB3's ``SAC`` too, so
``SAC("PointCloudPolicy", env)`` works as well as ``GAILSAC("PointCloudPolicy", env)``.

``critic_layer_norm=True`` (a policy keyword of :class:`PointCloudPolicy`, :class:`LayerNormMlpPolicy`
and :class:`LayerNormMultiInputPolicy`) puts a LayerNorm after every hidden layer of each Q-network,
as RLPD does; SB3's own critics have no such option. ``target_q_subset=k`` (of :class:`LayerNormMlpPolicy` and
:class:`LayerNormMultiInputPolicy`) takes the TD target's minimum over ``k`` of the ``n_critics`` target
Q-networks, drawn afresh at every update, as RLPD and REDQ do with an ensemble; SB3 takes it over all of them.
"""

from __future__ import annotations

import warnings
from typing import Any, Optional, cast

import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from stable_baselines3.sac.policies import Actor, MultiInputPolicy, SACPolicy
from torch import nn

from sb3_gasil.policies.shared_encoder import SharedEncoder, SharedEncoderView
from sb3_gasil.policies.torch_layers import PointCloudExtractor


class PointCloudCritic(ContinuousCritic):
    """Q-networks on features computed with the action fed to every point (the paper's critic).

    SB3's critic concatenates the action after the extractor; here the extractor
    sees it too (as the discriminator does), and the concatenation is kept.
    """

    def _features(self, obs: Any, actions: th.Tensor) -> th.Tensor:
        with th.set_grad_enabled(not self.share_features_extractor):
            preprocessed = preprocess_obs(obs, self.observation_space, normalize_images=self.normalize_images)
            return self.features_extractor(preprocessed, actions)

    def forward(self, obs: Any, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        qvalue_input = th.cat([self._features(obs, actions), actions], dim=1)
        return tuple(q_net(qvalue_input) for q_net in self.q_networks)

    def q1_forward(self, obs: Any, actions: th.Tensor) -> th.Tensor:
        return self.q_networks[0](th.cat([self._features(obs, actions), actions], dim=1))


class SharedEncoderCritic(ContinuousCritic):
    """Q-networks on a :class:`~sb3_gasil.policies.shared_encoder.SharedEncoder`'s features, the action joined after pooling.

    The encoder is this critic's module (so its optimizer and SB3's Polyak update of the target reach it);
    the actor reads it through a :class:`~sb3_gasil.policies.shared_encoder.SharedEncoderView`.
    """

    features_extractor: SharedEncoder

    def forward(self, obs: Any, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        qvalue_input = th.cat([self.features_extractor.critic_features(obs), actions], dim=1)
        return tuple(q_net(qvalue_input) for q_net in self.q_networks)

    def q1_forward(self, obs: Any, actions: th.Tensor) -> th.Tensor:
        return self.q_networks[0](th.cat([self.features_extractor.critic_features(obs), actions], dim=1))


class SharedEncoderActor(Actor):
    """SAC's actor on the critic's encoder, detached: features come from the view on raw observations."""

    features_extractor: SharedEncoderView

    def extract_features(self, obs: PyTorchObs, features_extractor: Any = None) -> th.Tensor:  # type: ignore[override]
        return self.features_extractor(obs)


def layer_normed(q_net: nn.Sequential) -> nn.Sequential:
    """The same Q-network (same layers, same weights) with a LayerNorm after each hidden linear layer."""
    layers: list[nn.Module] = []
    linears = [m for m in q_net if isinstance(m, nn.Linear)]
    for module in q_net:
        layers.append(module)
        if isinstance(module, nn.Linear) and module is not linears[-1]:
            layers.append(nn.LayerNorm(module.out_features))
    return nn.Sequential(*layers)


class CriticLayerNormMixin:
    """Adds ``critic_layer_norm`` to a SAC policy: LayerNorm in every Q-network (built before the optimizer)."""

    critic_layer_norm: bool = False

    def _init_layer_norm(self, critic_layer_norm: bool) -> None:
        self.critic_layer_norm = critic_layer_norm

    def _normed(self, critic: ContinuousCritic) -> ContinuousCritic:
        if self.critic_layer_norm:
            for idx, q_net in enumerate(critic.q_networks):
                normed = layer_normed(q_net)  # type: ignore[arg-type]
                critic.q_networks[idx] = normed
                critic.add_module(f"qf{idx}", normed)
        return critic

    def make_critic(self, features_extractor: Optional[BaseFeaturesExtractor] = None) -> ContinuousCritic:
        return self._normed(super().make_critic(features_extractor))  # type: ignore[misc]

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()  # type: ignore[misc]
        data["critic_layer_norm"] = self.critic_layer_norm
        return data


class TargetSubsetMixin:
    """Adds ``target_q_subset`` to a SAC policy: the target critic answers with that many of its ``n_critics``
    Q-values, drawn at random at every call, so that SB3's TD target (the minimum over what the target critic
    returns) is the minimum over a random subset (RLPD's and REDQ's ensemble target). ``None``: all of them.

    A forward hook on the target critic does it; SB3 calls the target critic for the TD target alone. The draw
    uses torch's global generator, which SB3 seeds with the model's ``seed``.
    """

    target_q_subset: Optional[int] = None

    def _init_target_subset(self, target_q_subset: Optional[int], n_critics: int) -> None:
        if target_q_subset is not None and (isinstance(target_q_subset, bool) or not isinstance(target_q_subset, int)
                                            or not 1 <= target_q_subset <= n_critics):
            raise ValueError(f"target_q_subset: expected None or an int in [1, n_critics={n_critics}], "
                             f"got {target_q_subset!r}")
        self.target_q_subset = target_q_subset

    def _build(self, lr_schedule: Schedule) -> None:
        super()._build(lr_schedule)  # type: ignore[misc]
        if self.target_q_subset is not None:
            self.critic_target.register_forward_hook(self._random_subset)  # type: ignore[attr-defined]

    def _random_subset(self, module: nn.Module, inputs: Any, output: tuple[th.Tensor, ...]) -> tuple[th.Tensor, ...]:
        picked = th.randperm(len(output))[: self.target_q_subset]
        return tuple(output[int(i)] for i in picked)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()  # type: ignore[misc]
        data["target_q_subset"] = self.target_q_subset
        return data


class LayerNormMlpPolicy(TargetSubsetMixin, CriticLayerNormMixin, SACPolicy):
    """SAC's ``MlpPolicy`` with ``critic_layer_norm`` (default True) and ``target_q_subset`` (default None)."""

    def __init__(self, *args: Any, critic_layer_norm: bool = True, target_q_subset: Optional[int] = None,
                 **kwargs: Any) -> None:
        self._init_layer_norm(critic_layer_norm)
        self._init_target_subset(target_q_subset, kwargs.get("n_critics", 2))
        super().__init__(*args, **kwargs)


class LayerNormMultiInputPolicy(TargetSubsetMixin, CriticLayerNormMixin, MultiInputPolicy):
    """SAC's ``MultiInputPolicy`` with ``critic_layer_norm`` (default True) and ``target_q_subset`` (default None)."""

    def __init__(self, *args: Any, critic_layer_norm: bool = True, target_q_subset: Optional[int] = None,
                 **kwargs: Any) -> None:
        self._init_layer_norm(critic_layer_norm)
        self._init_target_subset(target_q_subset, kwargs.get("n_critics", 2))
        super().__init__(*args, **kwargs)


#: The options of :class:`PointCloudPolicy` that decide how observations are encoded for actor and critics.
LAYOUT_OPTIONS = ("shared_critic_encoder", "next_action_from_target_encoder", "target_q_on_online_encoder")

#: :class:`PointCloudPolicy`'s encoder layouts by name, each giving all of :data:`LAYOUT_OPTIONS`, so that
#: one merged over a config's ``policy_kwargs`` is that layout whatever the config sets:
#: ``separate`` extractors; the ``shared`` critic encoder; shared with the actor's ``a'`` from the target
#: encoder (``shared-next-target``); shared with the target Q on the online encoder (``shared-online-next``).
ENCODER_LAYOUTS: dict[str, dict[str, bool]] = {
    name: {option: option in on for option in LAYOUT_OPTIONS}
    for name, on in (("separate", ()),
                     ("shared", ("shared_critic_encoder",)),
                     ("shared-next-target", ("shared_critic_encoder", "next_action_from_target_encoder")),
                     ("shared-online-next", ("shared_critic_encoder", "target_q_on_online_encoder")))
}


def resolve_encoder_layout(encoder_layout: str = "separate", **options: Optional[bool]) -> str:
    """The name of :data:`ENCODER_LAYOUTS` that ``encoder_layout`` and the older boolean options spell.

    The booleans (:data:`LAYOUT_OPTIONS`, ``None`` where not given) were the policy's keywords before
    ``encoder_layout``; given, they warn (:class:`DeprecationWarning`) and set their option over the named
    layout's, and what they spell must be one of the layouts.
    """
    if encoder_layout not in ENCODER_LAYOUTS:
        raise ValueError(f"encoder_layout: expected one of {sorted(ENCODER_LAYOUTS)}, got {encoder_layout!r}")
    given = {k: bool(v) for k, v in options.items() if v is not None}
    unknown = set(options) - set(LAYOUT_OPTIONS)
    if unknown:
        raise TypeError(f"resolve_encoder_layout: unknown option(s) {sorted(unknown)}; expected {list(LAYOUT_OPTIONS)}")
    if not given:
        return encoder_layout
    flags = {**ENCODER_LAYOUTS[encoder_layout], **given}
    if not flags["shared_critic_encoder"]:
        for option in ("next_action_from_target_encoder", "target_q_on_online_encoder"):
            if flags[option]:
                raise ValueError(f"{option}=True needs shared_critic_encoder=True (separate extractors have no "
                                 "shared encoder to read s' from)")
    if flags["next_action_from_target_encoder"] and flags["target_q_on_online_encoder"]:
        raise ValueError("next_action_from_target_encoder=True and target_q_on_online_encoder=True: expected at most "
                         "one (each encodes s' once, by the target's encoder or by the online one)")
    name = next(n for n, layout in ENCODER_LAYOUTS.items() if layout == flags)
    spelled = ", ".join(f"{k}={v}" for k, v in given.items())
    warnings.warn(f"PointCloudPolicy({spelled}): these options are now one, encoder_layout={name!r}; the old "
                  "ones will go in a later release", DeprecationWarning, stacklevel=4)
    return name


#: every key of ``policy_kwargs`` that takes part in choosing the encoder layout
LAYOUT_KEYS = ("encoder_layout", *LAYOUT_OPTIONS)


def layout_of(policy_kwargs: dict[str, Any]) -> str:
    """The encoder layout that ``policy_kwargs`` give :class:`PointCloudPolicy` (old boolean keys included)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return resolve_encoder_layout(policy_kwargs.get("encoder_layout", "separate"),
                                      **{k: policy_kwargs.get(k) for k in LAYOUT_OPTIONS})


def with_encoder_layout(policy_kwargs: dict[str, Any], layout: Optional[str]) -> dict[str, Any]:
    """``policy_kwargs`` with the encoder layout set to ``layout``, whatever they chose before (their old boolean
    keys too); ``None`` takes the layout keys out (for a policy that has no such option)."""
    out = {k: v for k, v in policy_kwargs.items() if k not in LAYOUT_KEYS}
    if layout is not None:
        out["encoder_layout"] = layout
    return out


class PointCloudPolicy(CriticLayerNormMixin, MultiInputPolicy):
    """SAC actor and critics on :class:`~sb3_gasil.policies.torch_layers.PointCloudExtractor` features.

    Actor and critics get extractors of their own (``share_features_extractor=False``),
    each with the full PointNet + Transformer + attention-pooling stack from the start.
    The critics' extractor also takes the action on every point
    (``critic_action_per_point``; impossible with a shared extractor, which the actor
    uses without an action). Every other argument is SB3's ``SACPolicy``'s.

    ``encoder_layout`` says how observations are encoded for the actor and the critics
    (:data:`ENCODER_LAYOUTS`; see :mod:`sb3_gasil.policies.shared_encoder` and ``docs/shared_encoder.md``):

    - ``"separate"``: each has an extractor of its own (SB3's ``share_features_extractor=False``).
    - ``"shared"``: one encoder for actor and critic, owned and trained by the critic (the critic optimizer
      holds its parameters, the actor optimizer does not), read detached by the actor, with the target
      critic's own copy as its Polyak average; each batch is encoded once per SAC update. The critic then
      takes the action after pooling (``critic_action_per_point`` is off: the actor has no action to put on
      the points). SB3's ``share_features_extractor=True`` is another thing: it encodes again on every call
      and trains the extractor with the actor's loss only; the two cannot be combined.
    - ``"shared-next-target"``: shared, and s' encoded once per update by the target's encoder, for the
      actor's next action and the target Q alike (one backbone pass fewer; the actor then acts on the Polyak
      average of its features there).
    - ``"shared-online-next"``: shared, and the target Q taken on the online encoder's features of s', those
      the actor's next action came from (DrQ-v2's target; one backbone pass fewer; the target's Q-networks
      stay the Polyak average, its encoder copy goes unused).

    :param critic_action_per_point: the critics' extractor takes the action on every point (the paper's critic)
    :param critic_layer_norm: a LayerNorm after each hidden layer of each Q-network
    :param encoder_layout: one of :data:`ENCODER_LAYOUTS` (above)
    :param shared_critic_encoder: deprecated: ``encoder_layout="shared"`` (or a ``shared-*`` layout)
    :param next_action_from_target_encoder: deprecated: ``encoder_layout="shared-next-target"``
    :param target_q_on_online_encoder: deprecated: ``encoder_layout="shared-online-next"``
    """

    def __init__(
        self,
        *args: Any,
        features_extractor_class: type = PointCloudExtractor,
        features_extractor_kwargs: Optional[dict[str, Any]] = None,
        share_features_extractor: bool = False,
        critic_action_per_point: bool = True,
        critic_layer_norm: bool = False,
        encoder_layout: str = "separate",
        shared_critic_encoder: Optional[bool] = None,
        next_action_from_target_encoder: Optional[bool] = None,
        target_q_on_online_encoder: Optional[bool] = None,
        **kwargs: Any,
    ) -> None:
        self.encoder_layout = resolve_encoder_layout(encoder_layout, shared_critic_encoder=shared_critic_encoder,
                                                     next_action_from_target_encoder=next_action_from_target_encoder,
                                                     target_q_on_online_encoder=target_q_on_online_encoder)
        options = ENCODER_LAYOUTS[self.encoder_layout]
        shared_critic_encoder = options["shared_critic_encoder"]
        if shared_critic_encoder and share_features_extractor:
            raise ValueError(f"encoder_layout={self.encoder_layout!r} and share_features_extractor=True: expected at "
                             "most one; the shared layouts already share the encoder (trained by the critic, not the actor)")
        self.next_action_from_target_encoder = options["next_action_from_target_encoder"]
        self.target_q_on_online_encoder = options["target_q_on_online_encoder"]
        self._init_layer_norm(critic_layer_norm)
        self.shared_critic_encoder = shared_critic_encoder
        self.critic_action_per_point = critic_action_per_point and not share_features_extractor and not shared_critic_encoder
        super().__init__(  # type: ignore[misc]
            *args,
            features_extractor_class=features_extractor_class,
            features_extractor_kwargs=features_extractor_kwargs,
            share_features_extractor=share_features_extractor,
            **kwargs,
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data["critic_action_per_point"] = self.critic_action_per_point
        data["encoder_layout"] = self.encoder_layout
        return data

    def _build(self, lr_schedule: Schedule) -> None:
        if not self.shared_critic_encoder:
            super()._build(lr_schedule)
            return
        # The critic first: it owns the encoder the actor reads.
        self.critic = self.make_critic()
        self.actor = self.make_actor()
        self.critic_target = self.make_critic()
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.actor.optimizer = self.optimizer_class(self.actor.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)  # type: ignore[call-arg]
        self.critic.optimizer = self.optimizer_class(self.critic.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)  # type: ignore[call-arg]
        self.critic_target.set_training_mode(False)
        self.shared_encoder.attach(self.critic.optimizer, self.actor.optimizer)
        if self.next_action_from_target_encoder:
            self.shared_encoder.read_next_from(cast(SharedEncoder, self.critic_target.features_extractor))
        if self.target_q_on_online_encoder:
            cast(SharedEncoder, self.critic_target.features_extractor).delegate_to(self.shared_encoder)

    @property
    def shared_encoder(self) -> SharedEncoder:
        """The online critic's encoder, which the actor reads (``shared_critic_encoder=True`` only)."""
        if not self.shared_critic_encoder:
            raise AttributeError("shared_encoder: this policy has shared_critic_encoder=False")
        return cast(SharedEncoder, self.critic.features_extractor)

    def make_actor(self, features_extractor: Optional[BaseFeaturesExtractor] = None) -> Actor:
        if not self.shared_critic_encoder:
            return super().make_actor(features_extractor)
        view = SharedEncoderView(self.shared_encoder)
        actor_kwargs = self._update_features_extractor(self.actor_kwargs, view)  # type: ignore[arg-type]
        return SharedEncoderActor(**actor_kwargs).to(self.device)

    def compiled_modules(self) -> list[nn.Module]:
        """The modules ``compile=True`` compiles: with the shared encoder, the networks inside it and the
        Q-networks (the memo around them stays eager); otherwise those of :func:`~sb3_gasil.common.compiled.policy_modules`."""
        if not self.shared_critic_encoder:
            return [self.actor.features_extractor, self.actor.latent_pi, self.critic, self.critic_target]
        critics = [self.critic, self.critic_target]
        return [self.actor.latent_pi, *(cast(SharedEncoder, c.features_extractor).extractor for c in critics),
                *(q for c in critics for q in c.q_networks)]

    def make_critic(self, features_extractor: Optional[BaseFeaturesExtractor] = None) -> ContinuousCritic:
        if self.shared_critic_encoder:
            encoder = SharedEncoder(self.observation_space, self.make_features_extractor(),
                                    normalize_images=self.normalize_images)
            critic_kwargs = self._update_features_extractor(self.critic_kwargs, encoder)
            return self._normed(SharedEncoderCritic(**critic_kwargs).to(self.device))
        if not self.critic_action_per_point or not issubclass(self.features_extractor_class, PointCloudExtractor):
            return super().make_critic(features_extractor)  # normed by the mixin
        extractor = self.features_extractor_class(
            self.observation_space, action_dim=int(self.action_space.shape[0]), **self.features_extractor_kwargs  # type: ignore[index, arg-type]
        )
        critic_kwargs = self._update_features_extractor(self.critic_kwargs, extractor)
        return self._normed(PointCloudCritic(**critic_kwargs).to(self.device))


def register_policy_alias() -> None:
    """Make ``"PointCloudPolicy"`` a policy name of SB3's SAC."""
    SAC.policy_aliases.setdefault("PointCloudPolicy", PointCloudPolicy)
