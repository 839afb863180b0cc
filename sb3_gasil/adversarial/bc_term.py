"""A behaviour-cloning term in the actor's loss: GAIL augmented with BC.

With it the actor minimises ``SAC's actor loss + w * L_BC`` where ``L_BC`` is computed on a batch of
expert pairs (s, a):

- ``loss="mse"``: the mean squared error between the policy's deterministic action (``tanh`` of the
  Gaussian's mean) and the expert action, averaged over the batch and the action dimensions;
- ``loss="log_likelihood"``: the negative log-likelihood of the expert action under the policy's
  squashed Gaussian, summed over the action dimensions and averaged over the batch. Expert actions are
  clipped to ``+-LOG_LIKELIHOOD_ACTION_BOUND`` first: an action at the box's edge has no finite
  pre-image under ``tanh``.

The weight ``w`` is ``coef`` (annealed linearly to ``coef_final`` over training when that is given),
times the batch's mean ``|Q(s, pi(s))|`` with ``weighting="q_scaled"``: the TD3+BC normalisation, which
keeps the BC term's share of the loss whatever the scale of the discriminator's reward (TD3+BC's
``alpha = 2.5`` is ``coef = 0.4`` here).

With the critic's shared encoder (``policy_kwargs={"encoder_layout": "shared"}`` or another ``shared-*`` layout,
:mod:`sb3_gasil.policies.shared_encoder`) the actor reads the encoder's features detached, so the term above fits the
actor's head only. ``encoder_coef`` (``bc_term={"encoder_coef": ...}``) adds ``encoder_coef * L_BC`` to the
*encoder's* loss as well: just before the critic's optimizer step, ``L_BC`` is taken on a batch of its own
through the encoder with its graph (:meth:`~sb3_gasil.policies.shared_encoder.SharedEncoder.actor_gradients`) and
its gradient with respect to the encoder's parameters alone is added to the critic loss's, so that the
critic's step trains the encoder on both. That weight is constant: neither annealed nor ``q_scaled``.

``pretrain_updates`` (``bc_term={"pretrain_updates": 10_000}``) starts the actor from behaviour cloning: before
the first SAC update of a model's training, :func:`pretrain_actor` fits the actor to expert pairs of the term's
source by the term's loss alone, for that many updates of an Adam optimizer of its own at the model's learning
rate (the SAC optimizers' moments are left untouched). A shared encoder is trained with the actor there (the
head would otherwise be fitted to random features), and the target critic is then set to the online one, whose
encoder has moved. It runs once per model: a model saved after it, loaded and trained on, does not run it again.
It needs no term in the loss (``coef=0``: a behaviour-cloned start that the adversarial reward alone trains on).

Why a hook and not a fork of SAC's ``train``: SB3 builds the actor loss inside ``train`` and steps the
actor's optimizer once per gradient step. The term's gradient is added to the actor's gradient just
before that step, by an optimizer step pre-hook, so one Adam step takes the sum, exactly as if the
term were part of the loss, for SAC and TQC alike. The critic's last forward pass before the actor's
step is ``Q(s, pi(s))`` of the actor's batch; a forward hook on the critic keeps its mean ``|Q|`` for
the ``q_scaled`` weighting.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
import warnings
from collections.abc import Mapping
from typing import Any, Callable, Optional, Union, cast

import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3.common.logger import Logger
from stable_baselines3.sac.policies import LOG_STD_MAX, LOG_STD_MIN
from torch.utils.hooks import RemovableHandle

from sb3_gasil.buffers.expert import SASamples


class BCTermEncoderWarning(UserWarning):
    """A BC term on an actor whose encoder it cannot train (the critic's shared encoder)."""


BC_LOSSES = ("mse", "log_likelihood")
BC_WEIGHTINGS = ("fixed", "q_scaled")
BC_SOURCES = ("demos", "expert_buffer")
#: expert actions are clipped to this before their log-likelihood is taken (``atanh(0.999) = 3.8``)
LOG_LIKELIHOOD_ACTION_BOUND = 0.999


def check_bc_args(coef: float, coef_final: Optional[float], loss: str, weighting: str,
                  source: str = BC_SOURCES[0], batch_size: Optional[int] = None, encoder_coef: float = 0.0,
                  pretrain_updates: int = 0, where: str = "bc_term") -> None:
    """Refuse a BC setting that cannot work, naming it as ``<where>.<field>``."""
    for name, value in (("coef", coef), ("coef_final", coef_final), ("encoder_coef", encoder_coef)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                                  or not np.isfinite(value) or value < 0):
            raise ValueError(f"{where}.{name}: expected a finite number >= 0, got {value!r}")
    for name, choice, allowed in (("loss", loss, BC_LOSSES), ("weighting", weighting, BC_WEIGHTINGS),
                                  ("source", source, BC_SOURCES)):
        if choice not in allowed:
            raise ValueError(f"{where}.{name}: expected one of {allowed}, got {choice!r}")
    if batch_size is not None and (isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer))
                                   or batch_size < 1):
        raise ValueError(f"{where}.batch_size: expected a positive int or None, got {batch_size!r}")
    if isinstance(pretrain_updates, bool) or not isinstance(pretrain_updates, (int, np.integer)) or pretrain_updates < 0:
        raise ValueError(f"{where}.pretrain_updates: expected an int >= 0, got {pretrain_updates!r}")
    if encoder_coef and coef == 0 and not coef_final:
        raise ValueError(f"{where}.encoder_coef={encoder_coef!r} needs a behaviour-cloning term: set "
                         f"{where}.coef > 0 too")


@dataclasses.dataclass(frozen=True)
class BCTermSettings:
    """The behaviour-cloning term's settings: the ``bc_term=`` of GAILSAC, GAILTQC and SACfD.

    Those constructors take this or a mapping of the same fields (``bc_term={"coef": 300, "encoder_coef": 300}``;
    a zoo config's ``hyperparams: {bc_term: {coef: 300}}``, ``--set bc_term.coef=300``). The default is no term.

    :param coef: the term's weight at the start of training (0 with no ``coef_final``: no term, the paper's method)
    :param coef_final: its weight at the end, reached linearly from ``coef`` (``None``: ``coef`` throughout)
    :param loss: ``"mse"`` (the deterministic action against the expert's) or ``"log_likelihood"`` (the expert
        action's negative log-likelihood under the policy)
    :param weighting: ``"fixed"``, or ``"q_scaled"``: the weight times the batch's mean ``|Q(s, pi(s))|``
        (TD3+BC's normalisation)
    :param source: where the term's expert pairs come from: ``"demos"`` (the demonstrations alone, the same in
        every method) or ``"expert_buffer"`` (GAIL's B_E, with the pushed successes of self-imitation)
    :param batch_size: expert pairs per actor update (``None``: the model's ``batch_size``)
    :param encoder_coef: with the critic's shared encoder (a ``shared*`` ``encoder_layout``), the term's weight
        in the encoder's loss, added to the critic's (0: the critic alone trains the encoder, and the term fits
        the actor's head only); needs ``coef > 0``
    :param pretrain_updates: updates of the actor (and of a shared encoder) on the BC loss alone before the first
        SAC update: a behaviour-cloned start (0: none; see :func:`pretrain_actor`)
    """

    coef: float = 0.0
    coef_final: Optional[float] = None
    loss: str = "mse"
    weighting: str = "fixed"
    source: str = "demos"
    batch_size: Optional[int] = None
    encoder_coef: float = 0.0
    pretrain_updates: int = 0

    def __post_init__(self) -> None:
        check_bc_args(self.coef, self.coef_final, self.loss, self.weighting, self.source, self.batch_size,
                      self.encoder_coef, self.pretrain_updates)

    @property
    def enabled(self) -> bool:
        """Whether there is a term at all (a weight that is not 0 at some point of training)."""
        return self.coef != 0 or bool(self.coef_final)

    @classmethod
    def of(cls, value: BCTermArg, where: str = "bc_term") -> BCTermSettings:
        """``value`` as settings: ``None`` (no term), a mapping of the fields, or settings already."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if not isinstance(value, Mapping):
            raise TypeError(f"{where}: expected a mapping of {FIELDS} or BCTermSettings, got {value!r}")
        unknown = sorted(set(value) - set(FIELDS))
        if unknown:
            raise ValueError(f"{where}.{unknown[0]}: unknown setting (unknown: {unknown}); the term's settings are "
                             f"{FIELDS}")
        try:
            return cls(**dict(value))
        except ValueError as err:  # the fields' own checks name them bc_term.<field>
            raise ValueError(str(err).replace("bc_term.", f"{where}.")) from None

    def changed(self) -> dict[str, Any]:
        """The settings that differ from the defaults (what a config needs to say)."""
        default = BCTermSettings()
        return {name: getattr(self, name) for name in FIELDS if getattr(self, name) != getattr(default, name)}


#: the settings' names, in order
FIELDS = tuple(field.name for field in dataclasses.fields(BCTermSettings))
#: what ``bc_term=`` takes
BCTermArg = Union[None, Mapping[str, Any], BCTermSettings]
#: the former flat keywords, one per setting (still taken, with a DeprecationWarning)
FLAT_NAMES = {f"bc_{name}": name for name in FIELDS}


def fold_flat_bc_args(kwargs: dict[str, Any], where: str = "") -> dict[str, Any]:
    """``kwargs`` with the former ``bc_*`` keywords (``bc_coef=300``) moved into its ``bc_term`` mapping.

    Warns (``DeprecationWarning``) when it finds one; a setting given both ways with two values is refused.
    The models saved before ``bc_term=`` existed keep their ``bc_*`` attributes: :func:`adopt_flat_bc_attributes`.

    :param where: where the keywords came from, for the messages (``"hyperparams"``, a config's path)
    """
    flat = {name: kwargs[name] for name in kwargs if name in FLAT_NAMES}
    if not flat:
        return kwargs
    prefix = f"{where}: " if where else ""
    warnings.warn(
        f"{prefix}{sorted(flat)} are deprecated: pass bc_term={{{', '.join(f'{FLAT_NAMES[k]!r}: {v!r}' for k, v in flat.items())}}}",
        DeprecationWarning, stacklevel=3)
    current = kwargs.get("bc_term")
    settings = dict(dataclasses.asdict(current) if isinstance(current, BCTermSettings) else (current or {}))
    for name, value in flat.items():
        field = FLAT_NAMES[name]
        if field in settings and settings[field] != value:
            raise ValueError(f"{prefix}{name}={value!r} and bc_term.{field}={settings[field]!r}: give it once")
        settings[field] = value
    folded = {k: v for k, v in kwargs.items() if k not in flat}
    folded["bc_term"] = settings
    return folded


def adopt_flat_bc_attributes(model: Any) -> BCTermSettings:
    """The settings of ``model``: its ``bc_term``, or, for a model saved before ``bc_term=`` existed, its
    ``bc_*`` attributes (removed from it)."""
    flat = {FLAT_NAMES[name]: model.__dict__.pop(name) for name in list(model.__dict__) if name in FLAT_NAMES}
    if flat:
        return BCTermSettings(**flat)
    return BCTermSettings.of(getattr(model, "bc_term", None))


def bc_loss(actor: Any, observations: Any, actions: th.Tensor, loss: str = "mse") -> th.Tensor:
    """The unweighted BC loss of ``actor`` (an SB3 SAC or TQC actor) on expert ``(observations, actions)``.

    :param actor: the policy's actor (``policy.actor``)
    :param observations: expert observations, as tensors on the actor's device
    :param actions: expert actions in the policy's [-1, 1] scale
    :param loss: ``"mse"`` or ``"log_likelihood"`` (see the module's docstring)
    """
    actions = actions.float()
    if loss == "mse":
        return F.mse_loss(actor(observations, deterministic=True), actions)
    mean_actions, log_std, kwargs = actor.get_action_dist_params(observations)
    distribution = actor.action_dist.proba_distribution(mean_actions, log_std, **kwargs)
    bound = LOG_LIKELIHOOD_ACTION_BOUND
    return -distribution.log_prob(actions.clamp(-bound, bound)).mean()


def cloning_loss(actor: Any, observations: Any, actions: th.Tensor, std_loss_coef: float = 0.01
                 ) -> tuple[th.Tensor, th.Tensor]:
    """Behaviour cloning's loss of ``actor`` on one batch (``actions`` in [-1, 1]), and its mean-action squared error.

    The mean action is fitted by squared error in action space; the standard deviation by the likelihood of the
    demos under the squashed Gaussian around that (detached) mean, through the log-std head alone, weighted by
    ``std_loss_coef``. A plain likelihood fit lets the demos' saturated dimensions (the gripper at +-1, pre-image
    at infinity) shrink their std without bound and dominate the shared layers.
    """
    if actor.use_sde:
        raise ValueError("behaviour cloning fits a squashed Gaussian actor; policy_kwargs use_sde=True is not supported")
    features = actor.extract_features(observations, actor.features_extractor)
    latent = actor.latent_pi(features)
    mean = actor.mu(latent)
    log_std = th.clamp(actor.log_std(latent.detach()), LOG_STD_MIN, LOG_STD_MAX)
    actions = actions.float()
    mse = th.mean((th.tanh(mean) - actions) ** 2)
    dist = actor.action_dist.proba_distribution(mean.detach(), log_std)
    nll = -dist.log_prob(actions.clamp(-LOG_LIKELIHOOD_ACTION_BOUND, LOG_LIKELIHOOD_ACTION_BOUND)).mean()
    return mse + std_loss_coef * nll, mse


def pretrain_actor(model: Any, sample: Callable[[int], SASamples], n_updates: int, batch_size: int,
                   loss: str = "mse", log_interval: int = 1000) -> list[float]:
    """Fit ``model``'s actor (and its critic's shared encoder, if it has one) to expert pairs, as
    :class:`~sb3_gasil.algorithms.bc.BC` does.

    With ``loss="mse"`` the loss is :func:`cloning_loss` (the mean by squared error, the standard deviation by
    likelihood through its own head, BC's default weight), with ``"log_likelihood"`` the term's :func:`bc_loss`.

    An Adam optimizer of its own, at the model's learning rate, steps the actor's parameters and the shared
    encoder's; the target critic is then set to the online critic (the encoder moved; the Q-networks did not).
    The mean loss of every ``log_interval`` updates goes to the model's logger as ``pretrain/bc_loss`` (with
    ``pretrain/updates`` and the env steps so far), one dumped row each, printed at ``verbose >= 1``.

    :param model: an SB3 SAC-family model with ``actor``, ``critic``, ``critic_target`` and ``policy``
    :param sample: draws ``batch_size`` expert pairs (actions in the policy's [-1, 1])
    :return: the mean loss of each ``log_interval`` updates
    """
    if n_updates < 1:
        return []
    actor, policy = model.actor, model.policy
    encoder = getattr(policy, "shared_encoder", None)
    params = [p for p in actor.parameters() if p.requires_grad]
    if encoder is not None:
        params += [p for p in encoder.parameters() if p.requires_grad]
    optimizer = th.optim.Adam(params, lr=float(model.lr_schedule(1.0)))
    gradients = encoder.actor_gradients() if encoder is not None else contextlib.nullcontext()
    policy.set_training_mode(True)
    means, window, start = [], [], time.perf_counter()
    with gradients:
        for update in range(1, n_updates + 1):
            samples = sample(batch_size)
            if loss == "mse":
                value, _ = cloning_loss(actor, samples.observations, samples.actions)
            else:
                value = bc_loss(actor, samples.observations, samples.actions, loss)
            optimizer.zero_grad()
            value.backward()
            optimizer.step()
            window.append(float(value.detach()))
            if update % log_interval == 0 or update == n_updates:
                means.append(float(np.mean(window)))
                window = []
                model.logger.record("pretrain/bc_loss", means[-1])
                model.logger.record("pretrain/updates", update)
                model.logger.record("time/total_timesteps", model.num_timesteps, exclude="tensorboard")
                model.logger.dump(step=model.num_timesteps)  # a row per window in progress.csv
                if model.verbose >= 1:
                    print(f"pretraining the actor: {update}/{n_updates} updates, BC loss {means[-1]:.4g}, "
                          f"{time.perf_counter() - start:.0f} s")
    if encoder is not None:
        encoder.clear()
    model.critic_target.load_state_dict(model.critic.state_dict())
    policy.set_training_mode(False)
    return means


def pretrain_once(model: Any, sample: Callable[[int], SASamples]) -> None:
    """Run :func:`pretrain_actor` for ``model.bc_term.pretrain_updates`` updates, unless ``model`` has already
    been pretrained (``model.actor_pretrained``, kept in its zip)."""
    settings: BCTermSettings = model.bc_term
    if not settings.pretrain_updates or getattr(model, "actor_pretrained", False):
        return
    pretrain_actor(model, sample, settings.pretrain_updates, int(settings.batch_size or model.batch_size),
                   settings.loss)
    model.actor_pretrained = True


class BehaviourCloningTerm:
    """Adds ``w * L_BC`` to the actor's loss of an SB3 SAC or TQC model (see the module's docstring).

    :param coef: the weight at the start of training
    :param coef_final: the weight at the end, reached linearly over training (``None``: ``coef`` throughout)
    :param loss: ``"mse"`` or ``"log_likelihood"``
    :param weighting: ``"fixed"`` or ``"q_scaled"`` (the weight times the batch's mean ``|Q(s, pi(s))|``)
    :param batch_size: expert pairs per actor update
    :param sample: draws ``batch_size`` expert pairs
    :param progress_remaining: the model's ``_current_progress_remaining`` (1 at the start, 0 at the end)
    :param encoder_coef: the term's weight in the shared encoder's loss (0: the critic alone trains it);
        more than 0 needs ``encoder`` at :meth:`attach`
    """

    def __init__(self, coef: float, coef_final: Optional[float], loss: str, weighting: str, batch_size: int,
                 sample: Callable[[int], SASamples], progress_remaining: Callable[[], float],
                 encoder_coef: float = 0.0) -> None:
        check_bc_args(coef, coef_final, loss, weighting, batch_size=batch_size, encoder_coef=encoder_coef)
        self.encoder_coef = float(encoder_coef)
        self.coef = float(coef)
        self.coef_final = None if coef_final is None else float(coef_final)
        self.loss = loss
        self.weighting = weighting
        self.batch_size = int(batch_size)
        self._sample = sample
        self._progress_remaining = progress_remaining
        self._actor: Any = None
        self._handles: list[RemovableHandle] = []
        self._last_q_abs: Optional[float] = None
        self._losses: list[float] = []
        self._weights: list[float] = []
        self._encoder: Any = None
        self._encoder_losses: list[float] = []

    @property
    def sample(self) -> Callable[[int], SASamples]:
        """Draws the term's expert pairs."""
        return self._sample

    def base_weight(self) -> float:
        """``coef``, annealed to ``coef_final`` by the training's progress."""
        if self.coef_final is None:
            return self.coef
        done = 1.0 - float(self._progress_remaining())
        return self.coef + (self.coef_final - self.coef) * min(max(done, 0.0), 1.0)

    def attach(self, actor: Any, critic: th.nn.Module, encoder: Any = None) -> None:
        """Hook the actor's optimizer (the term's gradient before each step), for ``q_scaled`` the critic,
        and with ``encoder_coef`` the critic's optimizer (the term's gradient into the shared ``encoder``)."""
        self.detach()
        if self.encoder_coef and encoder is None:
            raise ValueError("bc_term.encoder_coef > 0 trains the critic's shared encoder, and this policy has none "
                             "(policy_kwargs encoder_layout='separate'): the term already trains the actor's own "
                             "encoder; set bc_term.encoder_coef=0")
        self._actor = actor
        self._handles = [actor.optimizer.register_step_pre_hook(self._before_actor_step)]
        if self.weighting == "q_scaled":  # only that weighting reads |Q|: no work per critic call otherwise
            self._handles.append(critic.register_forward_hook(self._after_critic_forward))
        self._encoder = encoder if self.encoder_coef else None
        if self._encoder is not None:
            critic_optimizer = cast(th.optim.Optimizer, critic.optimizer)
            self._handles.append(critic_optimizer.register_step_pre_hook(self._before_critic_step))

    def detach(self) -> None:
        for handle in self._handles:
            handle.remove()
        self._handles = []

    def _after_critic_forward(self, module: th.nn.Module, inputs: Any, output: Any) -> None:
        values = th.cat([q.detach().reshape(-1) for q in output]) if isinstance(output, (tuple, list)) else output.detach()
        self._last_q_abs = float(values.abs().mean())

    def _before_actor_step(self, optimizer: th.optim.Optimizer, args: Any, kwargs: Any) -> None:
        weight = self.base_weight()
        if self.weighting == "q_scaled":
            if self._last_q_abs is None:
                raise RuntimeError("bc_term.weighting='q_scaled' needs the critic's Q(s, pi(s)) before the actor's step")
            weight *= self._last_q_abs
        if weight == 0.0:
            return
        samples = self._sample(self.batch_size)
        with th.enable_grad():
            loss = bc_loss(self._actor, samples.observations, samples.actions, self.loss)
            (weight * loss).backward()
        self._losses.append(float(loss.detach()))
        self._weights.append(weight)

    def _before_critic_step(self, optimizer: th.optim.Optimizer, args: Any, kwargs: Any) -> None:
        params = [p for p in self._encoder.parameters() if p.requires_grad]
        samples = self._sample(self.batch_size)
        with th.enable_grad(), self._encoder.actor_gradients():
            loss = bc_loss(self._actor, samples.observations, samples.actions, self.loss)
            (self.encoder_coef * loss).backward(inputs=params)  # accumulated on the encoder's .grad alone
        self._encoder_losses.append(float(loss.detach()))

    def record(self, logger: Logger) -> None:
        """Log the BC loss (unweighted) and its weight, averaged over the updates since the last call
        (and with ``encoder_coef`` the loss of the encoder's batch, ``train/bc_encoder_loss``)."""
        if self._losses:
            logger.record("train/bc_loss", float(np.mean(self._losses)))
            logger.record("train/bc_weight", float(np.mean(self._weights)))
        if self._encoder_losses:
            logger.record("train/bc_encoder_loss", float(np.mean(self._encoder_losses)))
        self._losses, self._weights, self._encoder_losses = [], [], []


def attach_bc_term(model: Any, sample: Callable[[], Callable[[int], SASamples]]) -> Optional[BehaviourCloningTerm]:
    """The term of an SB3 SAC-family ``model``'s ``bc_term`` settings, attached to its actor and critic.

    Detaches the model's earlier term (its ``bc_hook``) first: a rebuilt model, new demonstrations. ``None`` when
    the settings have no term.

    :param sample: makes the function that draws the term's expert pairs (called only when there is a term)
    """
    old = getattr(model, "bc_hook", None)
    if old is not None:
        old.detach()
    settings: BCTermSettings = model.bc_term
    if not settings.enabled:
        return None
    encoder = getattr(model.policy, "shared_encoder", None)  # None: no shared encoder (AttributeError)
    if encoder is not None and not settings.encoder_coef:
        warnings.warn(
            "a behaviour-cloning term with a shared encoder (policy_kwargs encoder_layout 'shared*'): it is trained "
            "by the critic's loss and the actor reads it detached, so the term fits only the actor's head (docs: "
            "GAIL augmented with BC, 'Not with the critic's shared encoder'). Give the actor an encoder of its own "
            "(encoder_layout='separate'), or set bc_term.encoder_coef > 0 to let the term train the shared encoder too",
            BCTermEncoderWarning, stacklevel=3)
    term = BehaviourCloningTerm(settings.coef, settings.coef_final, settings.loss, settings.weighting,
                                int(settings.batch_size or model.batch_size), sample(),
                                lambda: model._current_progress_remaining, encoder_coef=settings.encoder_coef)
    term.attach(model.actor, model.critic, encoder)
    return term
