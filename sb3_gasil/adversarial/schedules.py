"""Schedules of the progressive discriminator: where alpha is computed.

alpha blends the discriminator's two heads, ``(1 - alpha) * maxpool + alpha *
attention-pool``. It stays at 0 for a stabilising phase, rises linearly to 1,
then stays at 1 (the second stabilising phase).
"""

from __future__ import annotations

from dataclasses import dataclass

UNITS = ("disc_updates", "env_steps")


@dataclass(frozen=True)
class ProgressiveSchedule:
    """alpha as a function of a step count.

    The defaults follow the authors' public code: 2000 discriminator updates at
    alpha = 0, then alpha += 1/3000 per update.

    :param stable_steps: steps at alpha = 0 before growth starts
    :param growth_steps: steps over which alpha rises from 0 to 1
    :param unit: what a step is: ``"disc_updates"`` (discriminator gradient steps) or ``"env_steps"``
    """

    stable_steps: int = 2000
    growth_steps: int = 3000
    unit: str = "disc_updates"

    def __post_init__(self) -> None:
        if self.unit not in UNITS:
            raise ValueError(f"unit: expected one of {UNITS}, got {self.unit!r}")
        if self.stable_steps < 0:
            raise ValueError(f"stable_steps: expected >= 0, got {self.stable_steps}")
        if self.growth_steps < 0:
            raise ValueError(f"growth_steps: expected >= 0, got {self.growth_steps}")

    def alpha(self, steps_done: int) -> float:
        """alpha after ``steps_done`` steps, in [0, 1]."""
        if steps_done <= self.stable_steps:
            return 0.0
        if self.growth_steps == 0:
            return 1.0
        return min(1.0, (steps_done - self.stable_steps) / self.growth_steps)

    @property
    def full_at(self) -> int:
        """The first step count at which alpha is 1."""
        return self.stable_steps + self.growth_steps
