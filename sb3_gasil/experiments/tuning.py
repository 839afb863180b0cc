"""Optuna sweeps, with pruning on held-out success: GAILSAC's adversarial hyperparameters, or the
baselines' own (``algo: sacfd | bc``).

::

    study = optuna.create_study(direction="maximize", pruner=optuna.pruners.MedianPruner(n_warmup_steps=2),
                                storage="sqlite:///gasil.db", study_name="drawer", load_if_exists=True)
    config = ExperimentConfig.from_yaml("zoo_configs/fastdrawer.yml")
    study.optimize(make_objective(config, config.record_demos()), n_trials=20)
"""

from __future__ import annotations

from typing import Any, Callable, Optional, cast

import gymnasium as gym
import numpy as np
import optuna
from stable_baselines3.common.callbacks import BaseCallback

from sb3_gasil.experiments.evaluation import evaluate_success, model_policy
from sb3_gasil.experiments.zoo import ExperimentConfig


def search_space(config: ExperimentConfig, budget: int) -> Callable[[optuna.Trial], dict[str, Any]]:
    """The default sampler for a config: for GAILSAC, D's optimiser and cadence, plus what the method has.

    - every method: :func:`sample_adversarial_params`;
    - CLIB (IV, V): ``slot_capacity`` (``"auto"``, or 2k / 6k / 20k transitions per instance);
    - a progressive D (II, V): the schedule's phases in env steps, as shares of the budget
      (alpha = 0 for 10-40% of it, then a rise over 20-60% of it).

    For ``algo: sacfd`` :func:`sample_sacfd_params`, for ``algo: bc`` :func:`sample_bc_params`.
    """
    from sb3_gasil.adversarial.gail import METHODS

    if config.algo == "sacfd":
        return sample_sacfd_params
    if config.algo == "bc":
        return sample_bc_params

    switches = METHODS[config.method]

    def sample(trial: optuna.Trial) -> dict[str, Any]:
        params = sample_adversarial_params(trial)
        if switches["instance_balanced"]:
            params["slot_capacity"] = trial.suggest_categorical("slot_capacity", ["auto", 2000, 6000, 20000])
        if switches["progressive_discriminator"]:
            stable = trial.suggest_float("schedule_stable_share", 0.1, 0.4)
            growth = trial.suggest_float("schedule_growth_share", 0.2, 0.6)
            params["progressive_schedule"] = {"unit": "env_steps", "stable_steps": int(stable * budget),
                                              "growth_steps": max(1, int(growth * budget))}
        return params

    return sample


def sample_adversarial_params(trial: optuna.Trial) -> dict[str, Any]:
    """A search space over the discriminator side of GAILSAC."""
    return {
        "disc_learning_rate": trial.suggest_float("disc_learning_rate", 1e-5, 1e-3, log=True),
        "n_disc_updates": trial.suggest_int("n_disc_updates", 1, 10),
        "disc_train_freq": trial.suggest_categorical("disc_train_freq", [1, 4, 8, 16]),
        "disc_reward_form": trial.suggest_categorical("disc_reward_form", ["neg_log_d", "logit", "log_one_minus_d"]),
    }


def sample_sacfd_params(trial: optuna.Trial) -> dict[str, Any]:
    """A search space over SAC from demonstrations: the demos' share of each batch, the entropy
    coefficient's start (it matters most on a 0/1 reward; see :mod:`sb3_gasil.algorithms.sacfd`), the
    update-to-data ratio (``gradient_steps`` per ``train_freq``) and the learning rate."""
    return {
        "demo_ratio": trial.suggest_float("demo_ratio", 0.1, 0.75),
        "ent_coef": trial.suggest_categorical("ent_coef", ["auto_0.001", "auto_0.01", "auto_0.1"]),
        "gradient_steps": trial.suggest_categorical("gradient_steps", [1, 2, 4]),
        "learning_rate": trial.suggest_float("learning_rate", 1e-4, 1e-3, log=True),
    }


def sample_bc_params(trial: optuna.Trial) -> dict[str, Any]:
    """A search space over behaviour cloning: learning rate, batch size and weight decay."""
    return {
        "learning_rate": trial.suggest_float("learning_rate", 1e-4, 3e-3, log=True),
        "batch_size": trial.suggest_categorical("batch_size", [64, 128, 256]),
        "weight_decay": trial.suggest_categorical("weight_decay", [0.0, 1e-6, 1e-5, 1e-4]),
    }


def check_search_space(config: ExperimentConfig, sampler: Callable[[optuna.Trial], dict[str, Any]]) -> int:
    """Every value a search space can give, checked against the config before a trial runs.

    The sampler is run once on a throwaway in-memory study, which names its distributions; then each
    categorical choice, and each end of a numeric range, is given to the sampler again through an
    :class:`optuna.trial.FixedTrial` (the other parameters kept), and what it returns goes through
    :meth:`~sb3_gasil.experiments.zoo.ExperimentConfig.with_overrides`, which checks it. A value that opens a branch of the
    space with parameters of its own has those parameters drawn from the first sample where they exist.

    :returns: the number of combinations checked
    :raises ConfigError: naming the parameter and the value the config refuses
    """
    from sb3_gasil.experiments.zoo import ConfigError

    verbosity = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)  # no "new study created" line for the throwaway study
    try:
        probe = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0)).ask()
    finally:
        optuna.logging.set_verbosity(verbosity)
    sampled = sampler(probe)
    base = dict(probe.params)
    try:
        config.with_overrides(**sampled)
    except ConfigError as err:
        raise ConfigError(f"search space: {', '.join(f'{k}={v!r}' for k, v in base.items())}: {err}") from None
    checked = 1
    for name, dist in probe.distributions.items():
        if isinstance(dist, optuna.distributions.CategoricalDistribution):
            values = list(dist.choices)
        else:
            values = [dist.low, dist.high]  # type: ignore[attr-defined]
        for value in values:
            try:
                sampled = sampler(cast(optuna.Trial, optuna.trial.FixedTrial({**base, name: value})))
            except ValueError:  # a branch whose parameters the first sample did not draw
                continue
            try:
                config.with_overrides(**sampled)
            except ConfigError as err:
                raise ConfigError(f"search space: {name}={value!r}: {err}") from None
            checked += 1
    return checked


class TrialEvalCallback(BaseCallback):
    """Every ``eval_freq`` env steps, report held-out success to the trial and stop if Optuna prunes it.

    :param trial: the running trial
    :param eval_env: a single env of the category, split ``heldout``
    :param eval_freq: env steps between evaluations
    :param episodes_per_instance: evaluation episodes per held-out instance
    """

    def __init__(self, trial: optuna.Trial, eval_env: gym.Env, eval_freq: int, episodes_per_instance: int = 1) -> None:
        super().__init__()
        self.trial = trial
        self.eval_env = eval_env
        self.eval_freq = eval_freq
        self.episodes_per_instance = episodes_per_instance
        self.last_success = 0.0
        self.evaluations = 0
        self.pruned = False
        self._next_eval = eval_freq

    def _on_step(self) -> bool:
        if self.num_timesteps < self._next_eval:
            return True
        self._next_eval += self.eval_freq
        ids = self.eval_env.get_wrapper_attr("instance_ids")("heldout")
        rates = evaluate_success(model_policy(self.model), self.eval_env, ids, self.episodes_per_instance)
        self.last_success = float(np.mean(list(rates.values())))
        self.evaluations += 1
        self.trial.report(self.last_success, self.evaluations)
        if self.trial.should_prune():
            self.pruned = True
            return False
        return True


def make_objective(
    config: ExperimentConfig,
    demos: Any,
    n_timesteps: Optional[int] = None,
    eval_freq: int = 5000,
    episodes_per_instance: int = 1,
    sampler: Optional[Callable[[optuna.Trial], dict[str, Any]]] = None,
) -> Callable[[optuna.Trial], float]:
    """An objective that trains one model per trial from an experiment config and returns held-out success.

    :param config: the experiment (its algorithm, method, env, SAC settings); a trial's sampled values
        override the config's (:meth:`~sb3_gasil.experiments.zoo.ExperimentConfig.with_overrides`). A sampled combination the config refuses raises :class:`~sb3_gasil.experiments.zoo.ConfigError`
        (a ``ValueError``) in the trial, which Optuna records as a failed trial.
    :param demos: demonstrations shared by all trials
    :param n_timesteps: budget per trial (default: the config's; for BC, gradient updates)
    :param eval_freq: env steps (BC: gradient updates) between intermediate evaluations (Optuna's pruning points)
    :param episodes_per_instance: evaluation episodes per held-out instance
    :param sampler: maps a trial to the model's keyword arguments (default: :func:`search_space` of the config);
        every value it can give is checked first (:func:`check_search_space`)

    A trial whose training produces a non-finite number (:class:`~sb3_gasil.common.guards.NonFiniteError`)
    is pruned, with the error as its ``diverged`` user attribute, rather than ending the study.
    Each trial records the worker (``host:pid``) that ran it.
    """
    import os
    import socket

    from sb3_gasil.common.guards import NonFiniteError

    budget = int(n_timesteps or config.budget)
    sample = sampler or search_space(config, budget)
    check_search_space(config, sample)

    def objective(trial: optuna.Trial) -> float:
        trial.set_user_attr("worker", f"{socket.gethostname()}:{os.getpid()}")
        sampled = sample(trial)
        trial.set_user_attr("hyperparams", sampled)  # what the trial gave the model: see trial_config()
        trial_config = config.with_overrides(**sampled)
        model = trial_config.build_model(seed=trial.number, demos=demos, verbose=0)
        # The evaluation env is made as the training envs are (envs.make: wrappers, point-cloud source and all).
        eval_env = trial_config.make_env("heldout")
        callback = TrialEvalCallback(trial, eval_env, eval_freq, episodes_per_instance)
        try:
            model.learn(budget, callback=callback)
        except NonFiniteError as err:
            trial.set_user_attr("diverged", str(err))
            raise optuna.TrialPruned(f"diverged: {err}") from err
        if callback.pruned:
            raise optuna.TrialPruned()
        ids = eval_env.get_wrapper_attr("instance_ids")("heldout")
        rates = evaluate_success(model_policy(model), eval_env, ids, episodes_per_instance)
        return float(np.mean(list(rates.values())))

    return objective


def trial_config(config: ExperimentConfig, trial: optuna.trial.FrozenTrial) -> ExperimentConfig:
    """The experiment a finished trial ran (for example the study's best), ready to ``build_model``."""
    if "hyperparams" not in trial.user_attrs:
        raise KeyError(f"trial {trial.number} has no 'hyperparams' user attribute (not run by make_objective)")
    return config.with_overrides(**trial.user_attrs["hyperparams"])
