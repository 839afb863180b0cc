"""The error a demonstration file or trajectory raises when it cannot be used (shared by the demo readers)."""

from __future__ import annotations

from typing import Optional


class DemoFormatError(ValueError):
    """A demonstration file, or an in-memory trajectory, that cannot be used.

    :param source: the file (or ``"<memory>"``)
    :param episode: the episode id, if the fault belongs to one
    :param key: the key at fault, if any
    :param message: what was expected and what was found (kept as :attr:`detail`)
    """

    def __init__(self, source: str, message: str, episode: Optional[int] = None, key: Optional[str] = None) -> None:
        self.source = source
        self.episode = episode
        self.key = key
        self.detail = message
        where = source
        if episode is not None:
            where += f", episode {episode}"
        if key is not None:
            where += f", key '{key}'"
        super().__init__(f"{message} (in {where})")
