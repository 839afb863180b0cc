"""The scaling benchmark at its quick size: every part's figures, rows, tables and plots, and figures that make sense."""

import os

from benchmarks import scaling
from benchmarks.summary import rows


def test_scaling_quick_gives_sane_figures_rows_and_plots(tmp_path):
    result = scaling.run(quick=True, out=tmp_path)

    envs = result["envs"]
    assert envs["cpu_count"] == os.cpu_count()
    assert {name: t["env_counts"] for name, t in envs["tasks"].items()} == {"fastdrawer": [1, 2], "sapien_drawer": [1]}
    assert envs["tasks"]["sapien_drawer"]["env_kwargs"]["robot"] == "panda_fixed"
    for task in envs["tasks"].values():
        assert all(r > 0 for vec in ("subproc", "dummy") for r in task["steps_per_s"][vec])

    updates = result["updates"]
    for profile in updates["profiles"].values():
        assert all(len(s) == len(updates["batch_sizes"]) and min(s) > 0 for s in profile["seconds_per_step"].values())

    memory = result["memory"]
    for layout in ("compact", "sb3_native", "sb3_float32"):
        per = [r[layout]["bytes"] / r["transitions"] for r in memory["rows"]]
        assert max(per) - min(per) <= 1e-6 * max(per), layout  # linear in the buffer size
    for row in memory["rows"]:
        assert row["compact"]["bytes"] < row["sb3_native"]["bytes"] < row["sb3_float32"]["bytes"]
        for layout in ("compact", "sb3_native", "sb3_float32"):
            # a layout is computed only where it would not fit
            assert row[layout]["computed"] == (row[layout]["bytes"] > memory["available_bytes"])
    assert memory["rows"][-1]["transitions"] == 600_000 and memory["n_points"] == 1200
    assert 0 < memory["compact_terminal_bytes_per_transition"] < 0.05 * memory["bytes_per_transition"]["compact"]
    assert memory["compact_over_sb3_float32"] < 0.15

    names = [r["row"] for r in rows({"scaling": result})]
    assert sum("SubprocVecEnv" in n for n in names) == 2
    assert sum("per gradient step" in n for n in names) == 2
    assert sum("replay GiB" in n for n in names) == 1
    for png in ("scaling_envs.png", "scaling_updates.png", "scaling_memory.png"):
        assert (tmp_path / png).stat().st_size > 0
    table = (tmp_path / "scaling.md").read_text()
    assert "| GASIL-OpenCabinetDrawer-v0" in table and "GAILSAC / SAC" in table and "600,000" in table
