"""Recorded expert demos kept on disk, so that runs which would record the same ones read them instead.

Recording the scripted expert's demos on the SAPIEN tasks takes longer than a BC run's training here
(420 episodes of the drawer: about 12 minutes), and a study records the same ones once per method: every
method of a seed gets the same demo seed. :class:`DemoCache` keys a recording by everything it depends on:

- the settings that make it (env id, env kwargs, episodes per instance, seed, execution noise, ...: what the
  caller passes as ``settings``);
- the code that makes it: a digest of the package's source files that a recording runs (the recorder, the
  envs, and every module of the package they import, found by reading their import statements) and the
  versions of the simulator packages (``mani_skill``, ``sapien``, ``gymnasium``, ``numpy``), so that an edit of
  an expert, a point sampler or a wrapper records afresh instead of reading demos it would no longer make,
  while an edit of a learner keeps the entries.

A hit reads the files :func:`~sb3_gasil.data.demos.save_demos` wrote, which hold the same arrays bit for bit,
so a run on cached demos is the run it would be on freshly recorded ones (``tests/test_demo_cache.py``); a
miss records, stores and returns the stored entry read back, the same dataset a later hit gets.
A file that cannot be read (a damaged copy) is reported with a warning that names it and recorded again.
Entries are written whole or not at all (``save_demos`` writes under temporary names and moves them
into place), so two processes that miss at once both record and the last one's copy stays.

    cache = DemoCache("benchmarks/results/demo_cache")
    demos = cache.get_or_record({"env_id": ..., "seed": 7}, lambda: record_expert_demos(env, 10, seed=7))
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import warnings
from collections.abc import Mapping
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable, Optional, Union

from sb3_gasil.common.errors import DemoFormatError
from sb3_gasil.common.source import module_file, module_imports
from sb3_gasil.data.demos import DemoDataset, load_demos, save_demos

#: Packages whose versions are part of every key: they step, render and sample what the demos hold.
SIMULATOR_PACKAGES = ("mani_skill", "sapien", "gymnasium", "numpy")


#: Where a recording's code starts: the recorder and the envs (their experts, wrappers and point samplers).
RECORDING_ROOTS = ("sb3_gasil.data.demos", "sb3_gasil.envs")


def recording_sources() -> list[Path]:
    """The package's source files a recording runs: :data:`RECORDING_ROOTS` and every module of the package
    they import, directly or not (found by reading their import statements), and the ``__init__`` files of
    the packages around them (the top package's own imports, the learners, are not followed)."""
    root = Path(__file__).resolve().parent.parent  # the package folder
    seen: dict[str, Path] = {}
    todo = list(RECORDING_ROOTS)
    while todo:
        module = todo.pop()
        path = module_file(root, module)
        if module in seen or path is None:
            continue
        seen[module] = path
        todo.extend(sorted(module_imports(path, module) - {"sb3_gasil"}))
    # The enclosing packages' __init__ files run too; the top one's imports are the learners' API, not followed.
    for module in list(seen):
        for i in range(1, module.count(".") + 1):
            parent = ".".join(module.split(".")[:i])
            path = module_file(root, parent)
            if path is not None:
                seen.setdefault(parent, path)
    return sorted(set(seen.values()))


@lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """A digest of the source files a recording runs (:func:`recording_sources`) and the simulator packages'
    versions: an edit anywhere else in the package (a learner, a benchmark) keeps the entries."""
    digest = hashlib.sha256()
    root = Path(__file__).resolve().parent.parent  # the package folder
    for path in recording_sources():
        digest.update(str(path.relative_to(root)).encode())
        digest.update(path.read_bytes())
    for name in SIMULATOR_PACKAGES:
        try:
            version = importlib.metadata.version(name.replace("_", "-"))
        except importlib.metadata.PackageNotFoundError:
            version = "absent"
        digest.update(f"{name}={version}".encode())
    return digest.hexdigest()


def _canonical(settings: Mapping[str, Any]) -> str:
    try:
        return json.dumps(settings, sort_keys=True, separators=(",", ":"))
    except TypeError as err:
        raise TypeError(f"DemoCache: settings must be JSON values (numbers, strings, lists, dicts), got {settings!r}: "
                        f"{err}") from err


class DemoCache:
    """A directory of recorded demos, one ``<key>.h5`` + ``<key>.json`` pair per recording.

    :param directory: where the pairs live (created on the first write)
    """

    def __init__(self, directory: Union[str, Path]) -> None:
        self.directory = Path(directory)

    def key(self, settings: Mapping[str, Any]) -> str:
        """The entry's name: a digest of ``settings`` and of :func:`code_fingerprint`."""
        text = _canonical(settings) + "|" + code_fingerprint()
        return hashlib.sha256(text.encode()).hexdigest()[:24]

    def path(self, settings: Mapping[str, Any]) -> Path:
        """The ``.h5`` file of ``settings``' entry (it may not exist yet)."""
        return self.directory / f"{self.key(settings)}.h5"

    def get_or_record(self, settings: Mapping[str, Any], record: Callable[[], DemoDataset],
                      env_info: Optional[Mapping[str, Any]] = None) -> DemoDataset:
        """The entry of ``settings`` if there is a readable one, else ``record()``'s demos, stored first.

        :param settings: everything the recording depends on besides the code (JSON values)
        :param record: makes the demos on a miss
        :param env_info: stored in the entry's ``.json`` beside ``settings`` (``env_id`` and
            ``max_episode_steps`` there are what :func:`~sb3_gasil.data.demos.load_demos` reads)
        """
        path = self.path(settings)
        if path.is_file():
            try:
                dataset = load_demos(path)
            except (DemoFormatError, FileNotFoundError, OSError) as err:
                warnings.warn(f"DemoCache: {path} could not be read ({err}); recording the demos again", stacklevel=2)
            else:
                dataset.cache_path = path  # type: ignore[attr-defined]
                return dataset
        info = {**dict(env_info or {}), "demo_cache": {"settings": json.loads(_canonical(settings)), "code": code_fingerprint()}}
        save_demos(record(), path, info)
        # What a hit would return, read back from the entry: a run gets the same demos either way.
        dataset = load_demos(path)
        dataset.cache_path = path  # type: ignore[attr-defined]
        return dataset
