"""sb3-gasil ablate: runs methods x tasks x seeds, resumes after a kill, writes a Table III layout."""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

from sb3_gasil.experiments.cli import main

ROOT = Path(__file__).resolve().parent.parent
TINY = (
    "GASIL-FastDrawer-v0:\n"
    "  env_kwargs: {obs_mode: state, n_train: 2, n_heldout: 1}\n"
    "  n_envs: 2\n  n_timesteps: 100\n  policy: MlpPolicy\n  method: IV\n"
    "  demos: {episodes_per_instance: 1}\n"
    "  hyperparams: {learning_starts: 50, batch_size: 16, disc_batch_size: 16, buffer_size: 1000,\n"
    "                slot_capacity: 300, policy_kwargs: {net_arch: [16]}}\n"
    "  bc: {n_updates: 40}\n"
    "  eval: {episodes_per_instance: 1, freq: 50}\n"
)


def test_ablate_writes_the_table_the_csv_and_the_plot(tmp_path, capsys):
    cfg = tmp_path / "tiny.yml"
    cfg.write_text(TINY)
    out = tmp_path / "abl"
    rc = main(["ablate", "--configs", str(cfg), "--methods", "I", "IV", "BC", "--seeds", "0", "1", "--workers", "2",
               "--out", str(out)])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "6 runs to do, 0 already finished" in printed
    table = (out / "ablation.md").read_text().splitlines()
    rows = [line.split(" | ")[0].strip("| ") for line in table if line.startswith("| ") and "method" not in line and "---" not in line]
    assert rows == ["BC", "I", "IV"]
    assert all(line.rstrip(" |").endswith("2") for line in table if line.startswith(("| I ", "| IV ", "| BC ")))
    summary = json.loads((out / "ablation.json").read_text())
    assert summary["tasks"] == ["GASIL-FastDrawer-v0"]
    assert len(summary["cells"]["GASIL-FastDrawer-v0"]["IV"]["success_heldout"]) == 2
    with open(out / "ablation.csv") as f:
        lines = list(csv.DictReader(f))
    # 3 rows x 2 seeds x (2 train + 1 held-out instances) x 2 policies
    assert len(lines) == 3 * 2 * 3 * 2
    assert {r["split"] for r in lines} == {"train", "heldout"} and {r["policy"] for r in lines} == {"det", "stoch"}
    assert (out / "ablation_heldout.png").is_file()
    # A second call finds everything done and only rewrites the tables.
    assert main(["ablate", "--configs", str(cfg), "--methods", "I", "IV", "BC", "--seeds", "0", "1",
                 "--out", str(out)]) == 0
    assert "0 runs to do, 6 already finished" in capsys.readouterr().out
    assert main(["plot", *map(str, sorted((out / "GASIL-FastDrawer-v0").iterdir())), "--out",
                 str(tmp_path / "cmp.png")]) == 0
    assert (tmp_path / "cmp.png").is_file()


def test_ablate_resumes_after_it_was_killed(tmp_path):
    cfg = tmp_path / "tiny.yml"
    cfg.write_text(TINY)
    out = tmp_path / "abl"
    cmd = [sys.executable, "-m", "sb3_gasil.experiments.cli", "ablate", "--configs", str(cfg), "--methods", "I", "IV",
           "--seeds", "0", "1", "--workers", "1", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                            start_new_session=True)
    deadline = time.time() + 300
    while not list(out.glob("*/*/results.json")) and time.time() < deadline and proc.poll() is None:
        time.sleep(0.2)
    import os

    os.killpg(proc.pid, signal.SIGKILL)  # the pool's workers too
    proc.wait(timeout=60)
    finished = {p.parent.name: p.stat().st_mtime_ns for p in out.glob("*/*/results.json")}
    assert 1 <= len(finished) < 4
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    assert f"{4 - len(finished)} runs to do, {len(finished)} already finished" in res.stdout
    for name, mtime in finished.items():
        assert (out / "GASIL-FastDrawer-v0" / name / "results.json").stat().st_mtime_ns == mtime, "not run again"
    assert len(list(out.glob("*/*/results.json"))) == 4
