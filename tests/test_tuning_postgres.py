"""Optuna on a real PostgreSQL: two `sb3-gasil tune` workers share one study (how users scale sweeps out)."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import optuna
import pytest

from sb3_gasil.experiments.tuning import trial_config
from sb3_gasil.experiments.zoo import ExperimentConfig

ROOT = Path(__file__).resolve().parent.parent
# Debian's server binaries: /usr/lib/postgresql/<major>/bin (15 on Debian 12, 17 on Debian 13); the newest.
_FOUND = sorted(Path("/usr/lib/postgresql").glob("*/bin/initdb"), key=lambda p: int(p.parent.parent.name)
                if p.parent.parent.name.isdigit() else 0)
PG_BIN = _FOUND[-1].parent if _FOUND else Path("/usr/lib/postgresql/15/bin")
TINY = (
    "GASIL-FastDrawer-v0:\n"
    "  env_kwargs: {obs_mode: state, n_train: 2, n_heldout: 1}\n"
    "  n_envs: 2\n  n_timesteps: 100\n  policy: MlpPolicy\n  method: IV\n"
    "  demos: {episodes_per_instance: 1}\n"
    "  hyperparams: {learning_starts: 60, batch_size: 16, disc_batch_size: 16, buffer_size: 500,\n"
    "                policy_kwargs: {net_arch: [16]}}\n"
)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _as_postgres(cmd: list[str]) -> list[str]:
    """initdb refuses root: run the server tools as the postgres user when we are root."""
    if os.geteuid() == 0:
        return ["runuser", "-u", "postgres", "--", *cmd]
    return cmd


@pytest.fixture()
def postgres():
    import tempfile

    if not (PG_BIN / "initdb").is_file():
        pytest.skip(f"no PostgreSQL server binaries in {PG_BIN} (make install installs Debian's postgresql)")
    # Not pytest's tmp_path: its parents are private to this user, and the server runs as postgres.
    base = Path(tempfile.mkdtemp(prefix="sb3_gasil_pg_"))
    data, sock = base / "data", base / "sock"
    sock.mkdir()
    if os.geteuid() == 0:
        shutil.chown(base, "postgres")
        shutil.chown(sock, "postgres")
    port = _free_port()
    subprocess.run(_as_postgres([str(PG_BIN / "initdb"), "-D", str(data), "-U", "postgres", "--auth=trust", "-E", "UTF8"]),
                   check=True, capture_output=True, timeout=120)
    opts = f"-p {port} -k {sock} -c listen_addresses=127.0.0.1 -c max_connections=40"
    subprocess.run(_as_postgres([str(PG_BIN / "pg_ctl"), "-D", str(data), "-o", opts, "-l", str(base / "log"), "-w",
                                 "start"]), check=True, capture_output=True, timeout=120)
    try:
        subprocess.run(_as_postgres([str(PG_BIN / "createdb"), "-h", "127.0.0.1", "-p", str(port), "-U", "postgres",
                                     "optuna"]), check=True, capture_output=True, timeout=60)
        yield f"postgresql+psycopg://postgres@127.0.0.1:{port}/optuna"
    finally:
        subprocess.run(_as_postgres([str(PG_BIN / "pg_ctl"), "-D", str(data), "-m", "fast", "-w", "stop"]),
                       capture_output=True, timeout=120)
        shutil.rmtree(base, ignore_errors=True)


def test_two_tune_workers_share_one_postgres_study(tmp_path, postgres):
    cfg = tmp_path / "tiny.yml"
    cfg.write_text(TINY)
    optuna.create_study(study_name="shared", storage=postgres, direction="maximize")
    cmd = [sys.executable, "-m", "sb3_gasil.experiments.cli", "tune", "--config", str(cfg), "--trials", "2", "--eval-freq", "1000",
           "--storage", postgres, "--study-name", "shared"]
    workers = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
               for _ in range(2)]
    for w in workers:
        out, err = w.communicate(timeout=600)
        assert w.returncode == 0, err[-3000:]
        print(out.strip().splitlines()[-1])
    study = optuna.load_study(study_name="shared", storage=postgres)
    numbers = [t.number for t in study.trials]
    assert len(numbers) == 4 and len(set(numbers)) == 4, numbers
    by_worker = {t.user_attrs["worker"] for t in study.trials}
    assert len(by_worker) == 2, f"both workers' trials are in the study: {by_worker}"
    assert all(t.state == optuna.trial.TrialState.COMPLETE for t in study.trials)
    best = trial_config(ExperimentConfig.from_yaml(cfg), study.best_trial)
    model = best.build_model(seed=0, demos=best.record_demos(seed=0), verbose=0)
    assert model.n_disc_updates == study.best_trial.params["n_disc_updates"]
    assert model.disc_learning_rate == study.best_trial.params["disc_learning_rate"]
