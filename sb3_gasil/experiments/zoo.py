"""One experiment from a zoo config: its validated settings, its envs, its demos, its model, its run files.

A zoo config (``zoo_configs/*.yml``) has one top-level key, the env id, mapping to the run's
settings. :class:`ExperimentConfig` reads and checks it once - an unknown key, a bad type, a bad
value or two switches that contradict each other raise :class:`ConfigError` naming the file and
the key - and then builds everything from it, the same way for ``sb3-gasil train``, ``tune``, the
benchmarks and the tests::

    config = ExperimentConfig.from_yaml("zoo_configs/fastdrawer_paper_regime.yml").with_method("IV")
    demos = config.record_demos(seed=0)
    model = config.build_model(seed=0, demos=demos)
    model.learn(config.budget)
    heldout = config.make_env("heldout")      # envs.make, wrappers and all, as for training

Only the command line turns a :class:`ConfigError` into an exit status.
"""

from __future__ import annotations

import copy
import dataclasses
import inspect
import json
import subprocess
import warnings
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, ClassVar, Optional, Union

import yaml

if TYPE_CHECKING:
    from sb3_gasil.data.cache import DemoCache

#: What ``algo`` may name: GAILSAC (Methods I-V), SAC from demonstrations, behaviour cloning.
ALGOS = ("gailsac", "sacfd", "bc")
VEC_ENVS = ("dummy", "subproc")
_DICT_KEYS = ("env_kwargs", "eval_env_kwargs", "hyperparams", "demos", "eval", "sacfd", "bc")
_SUB_KEYS = {"demos": {"episodes_per_instance", "execution_noise", "on_bad_episode"}, "eval": {"episodes_per_instance", "freq", "min_episodes"}}


def learning_rate(value: Any) -> Union[float, Callable[[float], float]]:
    """A config's ``learning_rate``: a number, or ``"lin_<number>"`` (rl-baselines3-zoo's spelling): from that
    number at the start of training linearly down to 0 at its end (SB3's ``LinearSchedule``)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if value > 0:
            return float(value)
    elif isinstance(value, str) and value.startswith("lin_"):
        try:
            start = float(value[len("lin_"):])
        except ValueError:
            start = -1.0
        if start > 0:
            from stable_baselines3.common.utils import LinearSchedule

            return LinearSchedule(start, 0.0, 1.0)
    raise ValueError(f"expected a number > 0 or 'lin_<number>' (linear decay to 0 over training), got {value!r}")


def _with_schedules(values: dict[str, Any]) -> dict[str, Any]:
    """A deep copy of ``values`` (an algorithm may change the mappings it is given in place: SB3 adds ``use_sde``
    to ``policy_kwargs``, which must not reach the config), a ``learning_rate`` string made the schedule it names."""
    values = copy.deepcopy(values)
    if "learning_rate" in values:
        values["learning_rate"] = learning_rate(values["learning_rate"])
    return values


class ConfigError(ValueError):
    """A zoo config that cannot be run as written; the message names the file and the key."""


def _methods() -> dict[str, dict[str, bool]]:
    from sb3_gasil.adversarial.gail import METHODS

    return METHODS


def _hyperparam_choices() -> dict[str, tuple[Any, ...]]:
    """The names a ``str`` argument of GAILSAC or SACfD may take (for the frequencies, their unit's)."""
    from sb3_gasil.adversarial.discriminator import REWARD_FORMS
    from sb3_gasil.adversarial.gail import DISC_FREQ_UNITS, SELF_IMITATION_ACTIONS
    from sb3_gasil.adversarial.trainer import REWARD_SCALES
    from sb3_gasil.common.guards import NAN_POLICIES

    return {"train_freq": DISC_FREQ_UNITS, "disc_train_freq": DISC_FREQ_UNITS, "disc_reward_form": REWARD_FORMS,
            "disc_reward_scale": REWARD_SCALES, "nan_policy": NAN_POLICIES,
            "self_imitation_actions": SELF_IMITATION_ACTIONS}


def _default(cls: type, name: str) -> Any:
    """The default of keyword ``name`` in the first ``__init__`` up ``cls``'s MRO that has it."""
    for klass in cls.__mro__:
        init = klass.__dict__.get("__init__")
        if init is not None:
            param = inspect.signature(init).parameters.get(name)
            if param is not None and param.default is not param.empty:
                return param.default
    return None


#: the top-level key of an overlay: the config file it starts from
BASE_KEY = "base"


def _read_yaml(path: Path, chain: tuple[Path, ...]) -> Any:
    where = " (base of " + " <- ".join(str(p) for p in reversed(chain)) + ")" if chain else ""
    try:
        return yaml.safe_load(path.read_text())
    except OSError as err:
        raise ConfigError(f"{path}{where}: cannot read it ({err.strerror})") from err
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}{where}: expected YAML, got a parse error: {err}") from err


def _read_layers(path: Path, chain: tuple[Path, ...]) -> tuple[str, dict[str, Any], str]:
    """``(env_id, settings, source)`` of a config file, its ``base:`` chain merged in."""
    if path.resolve() in {p.resolve() for p in chain}:
        raise ConfigError(f"{path}: base files form a circle: " + " -> ".join(str(p) for p in (*chain, path)))
    raw = _read_yaml(path, chain)
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: expected a mapping with the env id as its key, got {type(raw).__name__}")
    base = raw.get(BASE_KEY)
    ids = [k for k in raw if k != BASE_KEY]
    if len(ids) != 1:
        raise ConfigError(f"{path}: expected exactly one top-level key (the env id){' besides base' if base else ''}, "
                          f"got {ids}")
    env_id, settings = str(ids[0]), raw[ids[0]]
    if base is None:
        return env_id, settings, str(path)
    if not isinstance(base, str):
        raise ConfigError(f"{path}: base: expected the path of a config file, got {base!r}")
    if settings is not None and not isinstance(settings, dict):
        raise ConfigError(f"{path}: {env_id}: expected a mapping of settings, got {type(settings).__name__}")
    base_id, base_settings, base_source = _read_layers(path.parent / base, (*chain, path))
    if not isinstance(base_settings, dict):
        raise ConfigError(f"{base_source}: {base_id}: expected a mapping of settings, got {type(base_settings).__name__}")
    return env_id, _merged(base_settings, settings or {}), f"{path} (over {base_source})"


def read_settings(path: Union[str, Path]) -> tuple[str, dict[str, Any]]:
    """``(env_id, settings)`` as a config file gives them, its ``base:`` files merged in, before any default or
    check (:meth:`ExperimentConfig.from_yaml` then fills in and checks them)."""
    env_id, settings, _ = _read_layers(Path(path), ())
    return env_id, settings


def _merged(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``over`` merged into ``base``: mappings key by key, other values replaced, ``None`` removing the key."""
    out = dict(base)
    for key, value in over.items():
        if value is None:
            out.pop(key, None)
        elif isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merged(out[key], value)
        else:
            out[key] = value
    return out


def _dotted_bc_overrides(values: dict[str, Any]) -> dict[str, Any]:
    """Overrides with the former flat names of the BC term's settings (``bc_coef``) as ``bc_term.<field>`` keys."""
    flat = [key for key in values if key.startswith("bc_") and key != "bc_term" and "." not in key]
    if not flat:
        return values
    from sb3_gasil.adversarial.bc_term import FLAT_NAMES

    flat = [key for key in flat if key in FLAT_NAMES]
    if flat:
        warnings.warn(f"overrides {flat} are deprecated: set {[f'bc_term.{FLAT_NAMES[k]}' for k in flat]}",
                      DeprecationWarning, stacklevel=3)
    return {(f"bc_term.{FLAT_NAMES[k]}" if k in flat else k): v for k, v in values.items()}


@dataclasses.dataclass(frozen=True)
class ExperimentConfig:
    """The settings of one experiment; see the module docstring. Build it with :meth:`from_yaml`."""

    env_id: str
    env_kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)
    eval_env_kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)
    n_envs: int = 4
    vec_env: str = "dummy"
    n_timesteps: int = 50_000
    method: str = "V"
    policy: str = "PointCloudPolicy"
    algo: str = "gailsac"
    hyperparams: dict[str, Any] = dataclasses.field(default_factory=dict)
    demos: dict[str, Any] = dataclasses.field(default_factory=dict)
    eval: dict[str, Any] = dataclasses.field(default_factory=dict)
    sacfd: dict[str, Any] = dataclasses.field(default_factory=dict)
    bc: dict[str, Any] = dataclasses.field(default_factory=dict)
    log_interval: int = 20
    #: where it came from (the file), for error messages
    source: str = dataclasses.field(default="<dict>", compare=False)

    def __post_init__(self) -> None:
        # the former flat bc_* keywords of a config's blocks, folded into their bc_term (with a warning)
        for block in ("hyperparams", "sacfd"):
            settings = getattr(self, block)
            if isinstance(settings, dict) and any(key.startswith("bc_") and key != "bc_term" for key in settings):
                from sb3_gasil.adversarial.bc_term import fold_flat_bc_args

                try:
                    object.__setattr__(self, block, fold_flat_bc_args(settings, f"{self.source}: {block}"))
                except ValueError as err:
                    raise ConfigError(str(err)) from None

    # --- reading and checking ----------------------------------------------------------
    @classmethod
    def from_yaml(cls, path: Union[str, Path]) -> ExperimentConfig:
        """A config file: one top-level key, the env id, over its settings; or an overlay of another file.

        An overlay names the file it starts from with a top-level ``base:`` (a path relative to the overlay) and
        gives only what changes: its settings are merged into the base's, a mapping key by key (all the way
        down), any other value in place of the base's, and ``null`` takes a key out. A base may be an overlay
        itself.
        """
        env_id, settings, source = _read_layers(Path(path), ())
        return cls.from_mapping(env_id, settings, source=source)

    @classmethod
    def from_mapping(cls, env_id: str, settings: Any, source: str = "<dict>") -> ExperimentConfig:
        """Check a config's settings (the mapping under the env id) and build the config."""
        if not isinstance(settings, dict):
            raise ConfigError(f"{source}: {env_id}: expected a mapping of settings, got {type(settings).__name__}")
        fields = {f.name for f in dataclasses.fields(cls)} - {"env_id", "source"}
        unknown = sorted(set(settings) - fields)
        if unknown:
            raise ConfigError(f"{source}: unknown keys {unknown} under {env_id}; known: {sorted(fields)}")
        config = cls(env_id=env_id, source=source, **{k: v for k, v in settings.items() if v is not None})
        config.validate()
        return config

    def _fail(self, key: str, message: str) -> ConfigError:
        return ConfigError(f"{self.source}: {self.env_id}.{key}: {message}")

    def validate(self) -> None:
        """Types, values, and switches that contradict each other; raises :class:`ConfigError`."""
        for key in _DICT_KEYS:
            value = getattr(self, key)
            if not isinstance(value, dict):
                raise self._fail(key, f"expected a mapping, got {type(value).__name__} {value!r}")
            allowed = _SUB_KEYS.get(key)
            unknown = sorted(set(value) - allowed) if allowed is not None else []
            if unknown:
                raise self._fail(f"{key}.{unknown[0]}", f"unknown key (unknown: {unknown}); known: {sorted(allowed or ())}")
        for key in ("n_envs", "n_timesteps", "log_interval"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise self._fail(key, f"expected a positive integer, got {value!r}")
        for key, n in (("demos.episodes_per_instance", self.demos.get("episodes_per_instance", 5)),
                       ("eval.episodes_per_instance", self.eval.get("episodes_per_instance", 3)),
                       ("eval.min_episodes", self.eval.get("min_episodes", 1)),
                       ("eval.freq", self.eval.get("freq", 1))):
            if isinstance(n, bool) or not isinstance(n, int) or n < 1:
                raise self._fail(key, f"expected a positive integer, got {n!r}")
        noise = self.demos.get("execution_noise", 0.0)
        values = noise if isinstance(noise, list) else [noise]
        if not values or any(isinstance(v, bool) or not isinstance(v, (int, float)) or not v >= 0 for v in values):
            raise self._fail("demos.execution_noise", f"expected a standard deviation >= 0 or a list of them, got {noise!r}")
        for key in ("method", "algo", "vec_env", "policy"):
            if not isinstance(getattr(self, key), str):
                raise self._fail(key, f"expected a name, got {getattr(self, key)!r} ({type(getattr(self, key)).__name__})")
        from sb3_gasil.data.demos import BAD_EPISODE_POLICIES

        if self.demos.get("on_bad_episode", "raise") not in BAD_EPISODE_POLICIES:
            raise self._fail("demos.on_bad_episode", f"expected one of {list(BAD_EPISODE_POLICIES)} (what an episode "
                             f"of a --demos file that cannot be used does), got {self.demos['on_bad_episode']!r}")
        methods = _methods()
        if self.method not in methods:
            raise self._fail("method", f"expected one of {sorted(methods)}, got {self.method!r}")
        if self.algo not in ALGOS:
            raise self._fail("algo", f"expected one of {ALGOS}, got {self.algo!r}")
        if self.vec_env not in VEC_ENVS:
            raise self._fail("vec_env", f"expected one of {VEC_ENVS}, got {self.vec_env!r}")
        if not isinstance(self.policy, str):
            raise self._fail("policy", f"expected a policy name such as 'PointCloudPolicy', got {self.policy!r}")
        by_method = sorted(set(self.hyperparams) & set(methods[self.method]))
        if by_method:
            raise self._fail(f"hyperparams.{by_method[0]}", "is set by `method` (Methods I-V); remove it from hyperparams")
        if self.algo == "gailsac":
            progressive = methods[self.method]["progressive_discriminator"]
            if "progressive_schedule" in self.hyperparams and not progressive:
                raise self._fail("hyperparams.progressive_schedule",
                                 f"method {self.method} has no progressive discriminator (only II and V grow D): "
                                 "the schedule would do nothing; set method: V (or II), or remove it")
            if "progressive" in self.hyperparams.get("disc_kwargs", {}):
                raise self._fail("hyperparams.disc_kwargs.progressive", "is set by `method` (II and V); remove it")
        for block, settings in (("hyperparams", self.hyperparams), ("sacfd", self.sacfd), ("bc", self.bc)):
            if "learning_rate" in settings:
                try:
                    learning_rate(settings["learning_rate"])
                except ValueError as err:
                    raise self._fail(f"{block}.learning_rate", str(err)) from None
        from sb3_gasil.common.arguments import ArgumentError

        try:
            self._check_arguments()
        except ArgumentError as err:
            raise ConfigError(f"{self.source}: {self.env_id}.{err}") from None

    def _check_arguments(self) -> None:
        """Every entry of the blocks that become keyword arguments, against what takes it
        (:func:`sb3_gasil.common.arguments.check_arguments`): names, types, ranges and choices, nested mappings too."""
        from sb3_gasil.common.arguments import ArgumentError, check_arguments, check_value
        from sb3_gasil.envs import env_arguments

        params, open_ended, env_choices = env_arguments(self.env_id)
        for block in ("env_kwargs", "eval_env_kwargs"):
            for key, value in getattr(self, block).items():
                if key not in params and not open_ended:
                    raise ArgumentError(f"{block}.{key}: not a keyword of {self.env_id}; it takes {sorted(params)}")
                check_value(f"{block}.{key}", value, params.get(key, Any), choices=env_choices.get(key))
        from sb3_gasil.algorithms.bc import BC
        from sb3_gasil.algorithms.gail_sac import GAILSAC
        from sb3_gasil.algorithms.sacfd import SACfD

        skip = ("self", "policy", "env", "expert_demos", "seed", "verbose", "_init_setup_model")
        hyper = _with_schedules(self.hyperparams)
        check_arguments(GAILSAC, hyper, "hyperparams", skip=skip, choices=_hyperparam_choices())
        from sb3_gasil.adversarial.bc_term import BCTermSettings

        for block, settings in (("hyperparams", hyper), ("sacfd", self.sacfd)):
            try:
                BCTermSettings.of(settings.get("bc_term"), f"{block}.bc_term")
            except (TypeError, ValueError) as err:
                raise ArgumentError(str(err)) from None
        check_arguments(SACfD, _with_schedules(self.sacfd), "sacfd", skip=skip, choices=_hyperparam_choices())
        check_arguments(BC, _with_schedules({k: v for k, v in self.bc.items() if k != "n_updates"}), "bc", skip=skip)
        if "n_updates" in self.bc:
            check_value("bc.n_updates", self.bc["n_updates"], int)
        algo_class: Any = {"gailsac": GAILSAC, "sacfd": SACfD, "bc": BC}[self.algo]
        policy_class = algo_class.policy_aliases.get(self.policy)
        if policy_class is None:
            raise ArgumentError(f"policy: expected one of {sorted(algo_class.policy_aliases)} for algo {self.algo}, "
                                f"got {self.policy!r}")
        policy_kwargs = hyper.get("policy_kwargs") or {}
        check_arguments(policy_class, policy_kwargs, "hyperparams.policy_kwargs",
                        skip=("self", "observation_space", "action_space", "lr_schedule"))
        extractor = policy_kwargs.get("features_extractor_class") or _default(policy_class, "features_extractor_class")
        if isinstance(extractor, type):
            from sb3_gasil.policies.torch_layers import HEADS

            check_arguments(extractor, policy_kwargs.get("features_extractor_kwargs") or {},
                            "hyperparams.policy_kwargs.features_extractor_kwargs",
                            skip=("self", "observation_space"), choices={"head": HEADS})
        optimizer = policy_kwargs.get("optimizer_class") or _default(policy_class, "optimizer_class")
        if isinstance(optimizer, type):
            check_arguments(optimizer, policy_kwargs.get("optimizer_kwargs") or {},
                            "hyperparams.policy_kwargs.optimizer_kwargs", skip=("self", "params"))
        from sb3_gasil.adversarial.discriminator import Discriminator
        from sb3_gasil.adversarial.schedules import UNITS, ProgressiveSchedule

        check_arguments(Discriminator, hyper.get("disc_kwargs") or {}, "hyperparams.disc_kwargs",
                        skip=("self", "observation_space", "action_space"))
        check_arguments(ProgressiveSchedule, hyper.get("progressive_schedule") or {}, "hyperparams.progressive_schedule",
                        choices={"unit": UNITS})

    # --- variants -------------------------------------------------------------------------
    def replace(self, **changes: Any) -> ExperimentConfig:
        """A copy with some settings changed, checked again."""
        config = dataclasses.replace(self, **changes)
        config.validate()
        return config

    def with_method(self, method: str) -> ExperimentConfig:
        """The same experiment with another method; a progressive schedule is kept only where it applies."""
        methods = _methods()
        if method not in methods:
            raise ConfigError(f"method: expected one of {sorted(methods)}, got {method!r}")
        hyper = dict(self.hyperparams)
        if not methods[method]["progressive_discriminator"]:
            hyper.pop("progressive_schedule", None)
        return self.replace(method=method, hyperparams=hyper)

    def with_hyperparams(self, **values: Any) -> ExperimentConfig:
        return self.replace(hyperparams={**self.hyperparams, **values})

    #: keys that belong in the ``sacfd`` / ``bc`` blocks rather than the shared ``hyperparams``
    _ALGO_KEYS: ClassVar[dict[str, tuple[str, ...]]] = {
        "sacfd": ("demo_ratio", "bc_term"),
        "bc": ("weight_decay", "std_loss_coef", "n_updates"),
    }

    def with_overrides(self, **values: Any) -> ExperimentConfig:
        """These values over the config's, each where the algorithm reads it: SACfD's own (``demo_ratio``,
        its BC term's ``bc_term``) in the ``sacfd`` block, BC's own arguments in the ``bc`` block, the rest in
        ``hyperparams`` (a tuned value thus wins over the block's). ``hyperparams``' ``bc_term`` is GAILSAC's:
        SACfD takes its term from its own block only, so a config shared by both sets them apart. A former flat
        name (``bc_coef=0``) sets its ``bc_term`` entry (``bc_term.coef=0``), with a DeprecationWarning.

        The config's own top-level settings are set in place, before the rest: ``algo=bc`` (the ``bc`` block then
        takes BC's keys), ``method=I`` (as :meth:`with_method`), ``n_envs``, ``n_timesteps``, ``policy``,
        ``vec_env``, ``log_interval``.

        A dotted key sets one entry inside a mapping and keeps the rest of it:
        ``policy_kwargs.encoder_layout=separate`` changes that option only, where
        ``policy_kwargs={...}`` replaces the whole mapping. A dotted key that starts with one of the config's
        own blocks sets an entry of that block: ``demos.execution_noise=0.1``, ``env_kwargs.n_points=128``,
        ``bc.n_updates=20000``, ``hyperparams.gamma=0.9``. Plain keys are applied first, dotted ones after."""
        values = _dotted_bc_overrides(values)
        top = {k: v for k, v in values.items() if k in self._TOP_KEYS}
        values = {k: v for k, v in values.items() if k not in top}
        config = self
        if "method" in top:
            config = config.with_method(top.pop("method"))
        if top:
            config = config.replace(**top)
        own = config._ALGO_KEYS.get(config.algo, ())
        plain = {k: v for k, v in values.items() if "." not in k}
        block = {k: v for k, v in plain.items() if k in own}
        config = config.with_hyperparams(**{k: v for k, v in plain.items() if k not in own})
        if block:
            config = config.replace(**{config.algo: {**getattr(config, config.algo), **block}})
        for key, value in values.items():
            if "." not in key:
                continue
            head, rest = key.split(".", 1)
            if head in _DICT_KEYS:
                config = config._with_entry(rest, value, head)
            else:
                config = config._with_entry(key, value, config.algo if head in own else "hyperparams")
        return config

    #: the config's own top-level settings that an override sets in place (not hyperparameters)
    _TOP_KEYS: ClassVar[tuple[str, ...]] = ("algo", "method", "policy", "n_envs", "vec_env", "n_timesteps",
                                            "log_interval")

    def _with_entry(self, key: str, value: Any, block: str) -> ExperimentConfig:
        """``block``'s mapping with the dotted ``key`` (``policy_kwargs.net_arch``) set to ``value``."""
        path = key.split(".")
        if not all(path):
            raise self._fail(f"{block}.{key}", "expected a dotted key with no empty part, such as policy_kwargs.net_arch")

        def put(mapping: dict[str, Any], depth: int) -> dict[str, Any]:
            name = path[depth]
            if depth == len(path) - 1:
                return {**mapping, name: value}
            inner = mapping.get(name, {})
            if not isinstance(inner, dict):
                where = ".".join(path[:depth + 1])
                raise self._fail(f"{block}.{where}", f"is {inner!r}, not a mapping: cannot set {key} inside it")
            return {**mapping, name: put(inner, depth + 1)}

        return self.replace(**{block: put(getattr(self, block), 0)})

    @property
    def budget(self) -> int:
        """What ``learn`` is given: env steps, or for ``algo: bc`` gradient updates (``bc.n_updates``)."""
        if self.algo == "bc":
            return int(self.bc.get("n_updates", 20_000))
        return int(self.n_timesteps)

    @property
    def label(self) -> str:
        """The method for GAILSAC runs, else the algorithm (run directory names)."""
        return self.method if self.algo == "gailsac" else self.algo

    def to_dict(self) -> dict[str, Any]:
        """The config as a zoo file holds it (``{env_id: settings}``)."""
        settings = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name not in ("env_id", "source")}
        return {self.env_id: settings}

    # --- building -------------------------------------------------------------------------
    def make_env(self, split: Optional[str] = None) -> Any:
        """One env through :func:`sb3_gasil.envs.make`; with a ``split`` it is an evaluation env."""
        from sb3_gasil.envs import make

        if split is None:
            return make(self.env_id, **self.env_kwargs)
        return make(self.env_id, **{**self.env_kwargs, **self.eval_env_kwargs, "split": split})

    def make_train_venv(self, seed: int) -> Any:
        """The vectorised training envs (``n_envs`` of them, ``vec_env`` kind)."""
        from stable_baselines3.common.env_util import make_vec_env
        from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

        from sb3_gasil.envs import make

        vec_classes: dict[str, Union[type[DummyVecEnv], type[SubprocVecEnv]]] = {"dummy": DummyVecEnv, "subproc": SubprocVecEnv}
        vec_cls = vec_classes[self.vec_env]
        return make_vec_env(partial(make, self.env_id), n_envs=self.n_envs, seed=seed, env_kwargs=dict(self.env_kwargs),
                            vec_env_cls=vec_cls)

    @property
    def demos_per_instance(self) -> int:
        return int(self.demos.get("episodes_per_instance", 5))

    def record_demos(self, seed: int = 0, episodes_per_instance: Optional[int] = None,
                     cache: Optional[Union[str, Path, DemoCache]] = None) -> Any:
        """The scripted expert's demonstrations on the training instances.

        :param cache: a :class:`~sb3_gasil.data.cache.DemoCache` (or its directory): demos recorded before with
            the same env settings, count, seed, execution noise and code are read from it, new ones stored in it
        :raises ConfigError: for a task with no scripted expert of the project's (ManiSkill's own tasks)
        """
        from sb3_gasil.data.cache import DemoCache
        from sb3_gasil.data.demos import record_expert_demos
        from sb3_gasil.envs import has_instances

        if not has_instances(self.env_id):
            raise ConfigError(f"{self.source}: {self.env_id} has no scripted expert of this project to record demos "
                              "with: pass a demo file (sb3-gasil train --demos FILE.h5; for ManiSkill's own tasks see "
                              "the docs' ManiSkill tasks page)")

        n = int(episodes_per_instance or self.demos_per_instance)
        noise = self.demos.get("execution_noise", 0.0)

        def record() -> Any:
            return record_expert_demos(self.make_env(), n, seed=seed, execution_noise=noise)

        if cache is None:
            return record()
        store = cache if isinstance(cache, DemoCache) else DemoCache(cache)
        settings = {"env_id": self.env_id, "env_kwargs": dict(self.env_kwargs), "split": "train",
                    "episodes_per_instance": n, "seed": int(seed), "execution_noise": noise}
        return store.get_or_record(settings, record, env_info={"env_id": self.env_id, "env_kwargs": dict(self.env_kwargs)})

    def build_model(self, seed: int, demos: Any, verbose: int = 1, env: Any = None) -> Any:
        """The model: GAILSAC with the method's switches, or a baseline on the same env, demos and SAC settings."""
        venv = env if env is not None else self.make_train_venv(seed)
        hyper = _with_schedules(self.hyperparams)
        if self.algo == "gailsac":
            from sb3_gasil.algorithms.gail_sac import GAILSAC

            switches: dict[str, Any] = _methods()[self.method]
            return GAILSAC(self.policy, venv, expert_demos=demos, seed=seed, verbose=verbose, **switches, **hyper)
        # The baselines share the env, demos and SAC settings; the discriminator's have no meaning there.
        from sb3_gasil.adversarial.gail import GAIL_ARGS

        shared = {k: v for k, v in hyper.items() if k not in GAIL_ARGS}
        if self.algo == "sacfd":
            from sb3_gasil.algorithms.sacfd import SACfD

            return SACfD(self.policy, venv, expert_demos=demos, seed=seed, verbose=verbose,
                         **{**shared, **_with_schedules(self.sacfd)})
        from sb3_gasil.algorithms.bc import BC

        bc_cfg = _with_schedules({k: v for k, v in self.bc.items() if k != "n_updates"})
        bc_shared: dict[str, Any] = {k: shared[k] for k in ("learning_rate", "batch_size", "policy_kwargs") if k in shared}
        if "policy_kwargs" in bc_shared:  # no critic in BC to train a shared encoder: the actor keeps its own
            from sb3_gasil.policies.sac import with_encoder_layout

            bc_shared["policy_kwargs"] = with_encoder_layout(bc_shared["policy_kwargs"], None)
        return BC(self.policy, venv, expert_demos=demos, seed=seed, verbose=verbose, **{**bc_shared, **bc_cfg})

    def write_run_files(self, out: Union[str, Path], **run: Any) -> dict[str, Any]:
        """``config.yml`` (this config, resolved) and ``run.json`` (``run`` plus the git commit) in ``out``."""
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "config.yml").write_text(yaml.safe_dump(self.to_dict(), sort_keys=False))
        info = {"config": self.source, "env_id": self.env_id, "algo": self.algo, "method": self.method, **run,
                "git_commit": git_commit()}
        (out / "run.json").write_text(json.dumps(info, indent=1))
        return info


def git_commit() -> Optional[str]:
    """The project's git commit, when it runs from a checkout."""
    try:
        res = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent, capture_output=True,
                             text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return res.stdout.strip() if res.returncode == 0 else None
