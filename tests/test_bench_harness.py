"""bench-quick's harness runs and writes its summary, so that `make bench` never breaks silently."""

import json

import pytest

from benchmarks import run_all


def test_bench_quick_harness_writes_the_summary(tmp_path):
    summary = run_all.main(["--quick", "--skip-learning", "--out", str(tmp_path),
                            "--only", "gail_overhead", "storage_bytes", "extractor_speed"])
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["rows"] == summary["rows"]
    names = [r["row"] for r in summary["rows"]]
    assert any(n.startswith("GAILSAC with D off") for n in names)
    assert sum(n.startswith("GAILSAC / SAC, official cadence") for n in names) == 2
    assert sum(n.startswith("GAILSAC / SAC, dense cadence") for n in names) == 2
    assert any("backbone" in n for n in names) and any("bytes per transition" in n for n in names)
    assert all(r["value"] is not None and r["value"] > 0 for r in summary["rows"])
    machine = summary["machine"]
    assert machine["cores"] >= 1 and machine["cpu"] and machine["versions"]["torch"]
    table = (tmp_path / "summary.md").read_text()
    assert "| row | value | goal | met | detail |" in table and "bench-quick" in table


def test_profile_breakdown_accounts_for_the_whole_run():
    from benchmarks import profile_breakdown as pb

    r = pb.measure("state", 1280, "V", "official")  # >= 8 episodes of 8 envs: a D phase happens
    assert set(r["seconds"]) == set(pb.PARTS)
    assert abs(sum(r["seconds"].values()) - r["total_seconds"]) < 1e-6
    assert min(r["seconds"][p] for p in ("env step", "policy inference", "SAC update", "D update",
                                         "reward relabelling")) > 0
    assert r["seconds"]["other"] >= 0 and r["sac_updates"] > 0 and r["disc_updates"] > 0


def test_cadence_benchmark_runs_both_cadences_and_gives_summary_rows(tmp_path):
    from benchmarks import cadence
    from benchmarks.summary import rows

    result = cadence.run(quick=True, workers=2, out=tmp_path)
    by_cadence = {r["cadence"]: r for r in result["runs"]}
    assert set(by_cadence) == {"profile", "official"}
    official = by_cadence["official"]
    assert official["n_envs"] == 8 and official["updates_per_env_step"] == 4 / 64
    assert by_cadence["profile"]["updates_per_env_step"] > official["updates_per_env_step"]
    assert [s for s, _, _ in official["curve"]] == [1000, 2000] and all(t >= 0 for _, _, t in official["curve"])
    names = [r["row"] for r in rows({"cadence": result})]
    assert sum(n.startswith("env steps to 0.5 held-out success") for n in names) == 2
    assert (tmp_path / "cadence_state.md").read_text().count("| official |") == 1


def test_gpu_check_runs_its_cpu_part_and_reports_the_gpu_parts_skipped():
    from benchmarks.devtools import gpu_check

    result = gpu_check.run(device="cpu", quick=True)
    speed = result["update_speed"]
    assert speed["device"] == "cpu" and speed["bf16_over_fp32_sac"] > 0
    assert all(speed[p]["sac_updates_per_s"] > 0 and speed[p]["disc_updates_per_s"] > 0 for p in ("fp32", "bf16"))
    assert result["physx_cuda"] == result["gailsac_run"] == "skipped: no CUDA device"
    table = gpu_check.markdown(result)
    assert "bf16 / fp32" in table and "skipped" in table


@pytest.mark.slow
@pytest.mark.maniskill
def test_mobile_tasks_benchmark_times_both_sources_for_both_robots():
    from benchmarks.studies import mobile_tasks

    result = mobile_tasks.run(quick=True, tasks=("GASIL-PushChair-v0",))
    assert set(result) == {"GASIL-PushChair-v0 panda_fixed", "GASIL-PushChair-v0 mobile_dual_panda"}
    for row in result.values():
        assert all(row["steps_per_s"][s]["steps_per_s"] > 0 for s in ("mesh", "camera"))
        assert row["expert"]["train"]["episodes"] == 3 and row["random"]["heldout"]["episodes"] == 3
    assert [row["action_dim"] for row in result.values()] == [8, 11]
    table = mobile_tasks.markdown(result)
    assert "| GASIL-PushChair-v0 | mobile_dual_panda | 11 |" in table


@pytest.mark.maniskill
def test_training_share_times_random_actions_and_training_on_the_same_envs(tmp_path):
    from benchmarks import training_share
    from benchmarks.summary import rows

    # the demos are recorded in the first heap's process and read from the cache in the second
    result = training_share.run(quick=True, steps=128, out=tmp_path, demo_cache=tmp_path / "demos")
    assert len(list((tmp_path / "demos").glob("*.h5"))) == 1
    # Each heap in a process of its own, both layouts in each.
    assert [(r["heap"], r["encoder"]) for r in result["runs"]] == [("default", "separate"), ("default", "shared"),
                                                                    ("kept", "separate"), ("kept", "shared")]
    for r in result["runs"]:
        assert r["task"] == "GASIL-OpenCabinetDrawer-v0" and r["n_points"] == 256 and r["source"] == "mesh"
        # Two rounds by turns (--quick): random actions before, between and after the training parts.
        assert r["rounds"] == 2 and len(r["random_steps_per_s"]) == 3 and len(r["share_per_round"]) == 2
        assert all(rate > 0 for rate in r["random_steps_per_s"])
        assert min(r["random_steps_per_s"]) <= r["random_pooled_steps_per_s"] <= max(r["random_steps_per_s"])
        assert r["share"] == pytest.approx(r["gailsac_steps_per_s"] / r["random_pooled_steps_per_s"])
        rates = r["random_steps_per_s"]
        for k, (share, sec) in enumerate(zip(r["share_per_round"], r["seconds_per_round"])):
            assert share == pytest.approx(64 / sec / ((rates[k] + rates[k + 1]) / 2))
        assert sum(r["seconds_per_round"]) == pytest.approx(r["profile"]["total_seconds"])
        prof = r["profile"]
        assert abs(sum(prof["seconds"].values()) - prof["total_seconds"]) < 1e-6
        assert prof["seconds"]["point-cloud wrapper"] > 0 and prof["seconds"]["SAC update"] > 0
        assert prof["steps"] == 128 and prof["sac_updates"] == 128 // 64 * 4  # the authors' cadence: 4 updates per 64 env steps
        wrapper = r["wrapper_in_random_actions"]
        assert wrapper["wrappers"] == 8 and 0 < wrapper["share_of_random_actions"] < 1
    share_rows = [x for x in rows({"training_share": result}) if x["row"].startswith("GAILSAC (V) / random-action")]
    assert len(share_rows) == 4 and "shared encoder(s), default heap" in share_rows[1]["row"]
    assert "separate encoder(s), kept heap" in share_rows[2]["row"]
    for row, r in zip(share_rows, result["runs"]):
        assert row["goal"] == ">= 0.5" and row["met"] == (r["share"] >= 0.5)
    heap_rows = [x for x in rows({"training_share": result}) if x["row"].startswith("kept / default heap")]
    assert len(heap_rows) == 2
    for row, encoder in zip(heap_rows, ("separate", "shared")):
        d, k = (r for r in result["runs"] if r["encoder"] == encoder)
        assert f"{encoder} encoder(s)" in row["row"] and row["value"] == pytest.approx(k["gailsac_steps_per_s"] / d["gailsac_steps_per_s"])
    assert (tmp_path / "training_share.png").stat().st_size > 0
    assert "| GASIL-OpenCabinetDrawer-v0 | kept | shared |" in (tmp_path / "training_share.md").read_text()


def test_training_share_rejects_steps_that_do_not_split_into_whole_rollouts():
    from benchmarks import training_share

    with pytest.raises(ValueError, match="do not split into 4 rounds of whole rollouts .64 env steps each.*multiple of 256"):
        training_share.measure("GASIL-OpenCabinetDrawer-v0", 320, rounds=4)
    with pytest.raises(ValueError, match="rounds must be >= 1"):
        training_share.measure("GASIL-OpenCabinetDrawer-v0", 256, rounds=0)


def test_shared_encoder_update_timing_runs_both_layouts_by_turns():
    from benchmarks import shared_encoder
    from benchmarks.summary import rows

    result = shared_encoder.run(quick=True)
    (r,) = result["runs"]
    assert r["n_points"] == 256 and r["separate_ms_per_update"] > 0 and r["shared_ms_per_update"] > 0
    assert len(r["ratio_per_round"]) == 2
    (row,) = [x for x in rows({"shared_encoder": result}) if x["row"].startswith("SAC update time, separate / shared")]
    assert row["value"] == r["ratio"] and row["met"] == (r["ratio"] >= 1.8)
    assert r["shared_next_from_target_ms_per_update"] > 0
    (row,) = [x for x in rows({"shared_encoder": result}) if x["row"].startswith("SAC update time, shared / shared with the next")]
    assert row["value"] == pytest.approx(r["shared_ms_per_update"] / r["shared_next_from_target_ms_per_update"])
    (row,) = [x for x in rows({"shared_encoder": result}) if x["row"].startswith("SAC update time, shared / shared with the target Q")]
    assert row["value"] == pytest.approx(r["shared_ms_per_update"] / r["shared_online_next_ms_per_update"])


def test_a_partial_rerun_keeps_the_other_benchmarks_rows_and_says_when_they_ran(tmp_path):
    # Full size (not --quick: quick figures are never kept), two fast benchmarks.
    first = run_all.main(["--skip-learning", "--out", str(tmp_path), "--only", "storage_bytes"])
    assert set(first["benchmarks"]) == {"storage_bytes"} and not first["benchmarks"]["storage_bytes"].get("kept")
    second = run_all.main(["--skip-learning", "--out", str(tmp_path), "--only", "env_speed"])
    assert second["benchmarks"]["storage_bytes"]["kept"] is True
    assert second["benchmarks"]["storage_bytes"]["date"] == first["benchmarks"]["storage_bytes"]["date"]
    names = [r["row"] for r in second["rows"]]
    assert any("bytes per transition" in n for n in names) and any("env steps/s, 1200-point clouds" in n for n in names)
    assert "Kept from earlier runs" in (tmp_path / "summary.md").read_text()
    with pytest.raises(SystemExit):
        run_all.main(["--out", str(tmp_path), "--only", "no_such_bench"])


def test_rollout_windows_tell_a_run_that_holds_from_one_that_falls(tmp_path):
    from benchmarks.studies.paper_regime import rollout_windows

    def progress(name, success):
        path = tmp_path / name
        rows = ["time/total_timesteps,rollout/ep_rew_mean"] + [f"{1000 * (i + 1)},{v}" for i, v in enumerate(success)]
        path.write_text("\n".join(rows) + "\n")
        return path

    # 100 rows of 1000 steps: a peak of 0.6 at 50-59k, then 0.2 (falls) or 0.55 (holds) over the last 20k.
    falls = [0.1] * 49 + [0.6] * 10 + [0.3] * 20 + [0.2] * 21
    w = rollout_windows(progress("falls.csv", falls))
    assert w == {"best_10k": pytest.approx(0.6), "last_20": pytest.approx(0.2), "holds": False}
    holds = [0.1] * 49 + [0.6] * 10 + [0.3] * 20 + [0.55] * 21
    assert rollout_windows(progress("holds.csv", holds))["holds"]
    assert rollout_windows(tmp_path / "missing.csv") is None


@pytest.mark.maniskill
def test_wrapper_cost_times_the_wrapper_with_and_without_its_pose_reader_by_turns():
    from benchmarks import wrapper_cost
    from benchmarks.summary import rows

    result = wrapper_cost.run(quick=True)
    (r,) = result["rows"]
    assert r["robot"] == "panda_fixed" and r["pose_rows"] > 10
    assert 0 < r["ms"]["direct"] < r["ms"]["step"] and r["ms"]["maniskill"] > 0
    assert 0 < r["share"] < 1 and 0 < r["share_before"] < 1
    (row,) = [x for x in rows({"wrapper_cost": result}) if x["row"].startswith("point-cloud wrapper / env step")]
    assert row["value"] == r["share"] and row["met"] == (r["share"] <= wrapper_cost.GOAL)
    assert "| GASIL-OpenCabinetDrawer-v0 | panda_fixed |" in wrapper_cost.markdown(result)


def _fake_learning_run(calls):
    def run_one(method, seed, steps, profile, extra=None, eval_freq=None):
        layout = extra["policy_kwargs"]["encoder_layout"]
        shared = layout != "separate"
        calls.append((seed, shared, layout == "shared-online-next"))
        return {"method": method, "seed": seed, "steps": steps, "profile": profile, "gradient_updates": steps // 2,
                "train_seconds": 50.0 if shared else 100.0, "success_heldout": 0.1 * seed,
                "success_heldout_stoch": 0.2, "success_train": 0.3}
    return run_one


def test_the_shared_encoder_learning_study_resumes_and_merges_seeds_run_side_by_side(tmp_path, monkeypatch):
    from benchmarks import learning, shared_encoder

    calls = []
    monkeypatch.setattr(learning, "run_one", _fake_learning_run(calls))
    shared_encoder.main(["learning", "--seeds", "0", "--steps", "100", "--out", str(tmp_path), "--name", "s0"])
    # Each variant is its own layout whatever the profile sets (fastdrawer_pointcloud.yml: the target Q on the
    # online features): "shared" is the shared encoder with the target's own copy.
    assert calls == [(0, False, False), (0, True, False)]
    # Resumed with one more seed: seed 0 is kept, not run again.
    shared_encoder.main(["learning", "--seeds", "0", "1", "--steps", "100", "--out", str(tmp_path), "--name", "s0"])
    assert calls[2:] == [(1, False, False), (1, True, False)]
    shared_encoder.main(["learning", "--seeds", "2", "--steps", "100", "--out", str(tmp_path), "--name", "s2"])
    merged = shared_encoder.merge([tmp_path / "s0.json", tmp_path / "s2.json"], tmp_path, "all")
    assert [(r["variant"], r["seed"]) for r in merged["runs"]] == [
        (v, s) for s in (0, 1, 2) for v in ("separate", "shared")]
    assert merged["means"]["shared"]["success_heldout"] == pytest.approx(0.1)
    assert merged["means"]["separate"]["n_seeds"] == 3 and merged["seconds_ratio"] == pytest.approx(2.0)
    assert "| **shared, mean of 3** |" in (tmp_path / "all.md").read_text()
    assert (tmp_path / "all.png").stat().st_size > 0
    # The same run twice, or another budget, is refused with the file named.
    with pytest.raises(ValueError, match="s0.json: separate seed 0 is in"):
        shared_encoder.merge([tmp_path / "s0.json", tmp_path / "s0.json"], tmp_path, "twice")
    with pytest.raises(ValueError, match="s0.json: run 0 .* has 100 env steps, this study 200"):
        shared_encoder.main(["learning", "--seeds", "0", "--steps", "200", "--out", str(tmp_path), "--name", "s0"])
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(ValueError, match="broken.json: not a learning table"):
        shared_encoder.merge([tmp_path / "broken.json"], tmp_path, "x")


def test_expert_gap_names_fetchs_action_parts_and_reads_its_gripper(tmp_path):
    import numpy as np

    from benchmarks.studies import expert_gap
    from sb3_gasil.experiments.evaluation import ExpertGapEpisode

    expert = np.zeros((4, 12), np.float32)
    policy = expert.copy()
    policy[:, 10:12] = 1.0  # the base off by 1 in both of its dimensions, the rest exact
    policy[2:, 6] = -1.0  # the gripper (index 6, not the last) closes at step 2
    probes = np.array([[0.3, 0, 0], [0.2, 0, 0], [0.1, 0, 0], [0.0, 0, 0]])
    episode = ExpertGapEpisode(0, 1, False, "policy", policy, expert, ["drive", "drive", "grip", "grip"], probes)
    summary = expert_gap.summarise([episode])
    assert summary["parts"]["base"] == 1.0 and summary["parts"]["move"] == 0.0
    assert summary["parts"]["grip"] == pytest.approx(0.5) and summary["by_phase"]["drive"]["base"] == 1.0
    assert expert_gap.closing_distance([episode])["median_m"] == pytest.approx(0.1)
    row = {**summary, "run": "r", "drive": "policy", "split": "train", "closing": None}
    expert_gap.write_report([row], tmp_path / "gap")
    text = (tmp_path / "gap.md").read_text()
    assert "gap MSE, all / move / turn / grip / body / base |" in text
    assert "| r | policy | drive | 2 | 0.1667 | 0.0000 | 0.0000 | 0.0000 | 0.0000 | 1.0000 |" in text
    assert expert_gap.action_parts(3) == {"action": slice(0, None)}


def test_heap_cost_times_each_heap_in_processes_of_its_own_by_turns(tmp_path):
    summary = run_all.main(["--quick", "--skip-learning", "--out", str(tmp_path), "--only", "heap_cost"])
    assert summary["machine"]["heap"] == "kept"  # make bench's own process keeps the heap, as sb3-gasil does
    res = json.loads((tmp_path / "heap_cost.json").read_text())
    # Each round's process reports the setting it ran under: the default one was never kept.
    assert [r["heap"] for r in res["per_round"]["default"]] == ["default"]
    assert [r["heap"] for r in res["per_round"]["kept"]] == ["kept"]
    for heap in ("default", "kept"):
        assert res["median"][heap]["forward_ms"] > 0 and res["median"][heap]["forward_backward_ms"] > 0
    row = next(r for r in summary["rows"] if r["row"].startswith("default / kept heap, point-cloud extractor"))
    assert row["value"] == res["default_over_kept"]["forward_backward_ms"]
    assert "| default / kept |" in (tmp_path / "heap_cost.md").read_text()


def test_backbone_against_a_revision_swaps_the_backbones_by_turns_and_puts_its_own_back(tmp_path):
    import types

    from benchmarks.devtools import backbone_against
    from sb3_gasil.policies import torch_layers

    own = torch_layers.PointCloudBackbone.forward
    methods = set(vars(torch_layers.PointNet))
    # HEAD is in every clone, a shallow one too.
    assert hasattr(backbone_against.load_revision("HEAD"), "PointNet")
    backbone_against.main(["--rev", "HEAD", "--profiles", "FastDrawer, 256 points", "--rounds", "2",
                           "--updates-per-round", "1", "--out", str(tmp_path)])
    result = json.loads((tmp_path / "backbone_against.json").read_text())
    (res,) = result["results"]
    assert [r["layout"] for r in res["rows"]] == list(backbone_against.LAYOUTS)
    for row in res["rows"]:
        assert row["revision_ms"] > 0 and row["checkout_ms"] > 0 and len(row["ratio_per_round"]) == 2
    assert "| FastDrawer, 256 points | separate |" in (tmp_path / "backbone_against.md").read_text()
    assert torch_layers.PointCloudBackbone.forward is own and set(vars(torch_layers.PointNet)) == methods
    # A revision whose forward calls a PointNet method this checkout lacks: added for its turns only.
    old = types.ModuleType("old")
    old.PointCloudBackbone = type("PointCloudBackbone", (), {"forward": lambda self, obs, extra=None: None})
    old.PointNet = type("PointNet", (), {"gone_method": lambda self: 1})
    swap, added = backbone_against._swapper(old)
    assert added == ["gone_method"] and torch_layers.PointNet.gone_method(None) == 1
    swap(True)
    assert torch_layers.PointCloudBackbone.forward is old.PointCloudBackbone.forward
    swap(False)
    delattr(torch_layers.PointNet, "gone_method")
    assert torch_layers.PointCloudBackbone.forward is own
    with pytest.raises(SystemExit, match="cannot read"):
        backbone_against.load_revision("no-such-revision")


def test_memory_flat_reads_growth_from_a_quarter_of_the_run_and_what_the_replay_rows_explain(tmp_path):
    import numpy as np
    from gymnasium import spaces
    from stable_baselines3.common.buffers import ReplayBuffer

    from benchmarks import memory_flat

    buffer = ReplayBuffer(100, spaces.Box(-1, 1, (5,)), spaces.Box(-1, 1, (2,)), n_envs=2)
    assert memory_flat._row_bytes(buffer) == 2 * (5 + 5 + 2 + 1 + 1 + 1) * 4  # obs, next obs, actions, reward, done, timeout
    mb = 2**20
    result = {"steps": 4000, "n_envs": 2, "replay_row_bytes": 1024, "gradient_updates": 10, "config": "c.yml",
              "method": "I", "trace": [(0, 100 * mb), (1000, 200 * mb), (2000, 205 * mb), (4000, 210 * mb)]}
    g = memory_flat.growth(result)
    assert g["rss_25_mb"] == 200 and g["rss_100_mb"] == 210 and abs(g["growth"] - 0.05) < 1e-12
    assert abs(g["replay_rows_mb"] - 1500 * 1024 / mb) < 1e-12
    table = memory_flat.markdown({"no_term": result, "bc_term": {**result, "trace": [(0, mb), (1000, mb), (4000, 2 * mb)]}})
    assert "| no_term | 4000 | 10 | 200 | 210 | 5.0% |" in table and "| 100.0% |" in table and "not met" in table
    assert memory_flat.plot({"no_term": result}, tmp_path / "m.png").stat().st_size > 0
    rows = {r["row"]: r for r in __import__("benchmarks.summary", fromlist=["rows"]).rows(
        {"memory_flat": {"growth": {"no_term": g}}})}
    (row,) = rows.values()
    assert row["met"] and abs(row["value"] - 0.05) < 1e-12
    assert np.isfinite(row["value"])


def test_committed_results_name_files_inside_the_repository_relative_to_it_and_others_by_a_label(tmp_path):
    from benchmarks.summary import REPO_ROOT, shown_path

    assert shown_path(REPO_ROOT / "zoo_configs" / "pushcube.yml", "x") == "zoo_configs/pushcube.yml"
    entry = tmp_path / "cache" / "0c58.h5"
    assert shown_path(entry, "demo-cache") == "<demo-cache>/0c58.h5"
    assert shown_path(tmp_path / "d" / "PushCube-v1" / "motionplanning" / "p.h5", "demo-dir", keep=3) == \
        "<demo-dir>/PushCube-v1/motionplanning/p.h5"
    # no committed result names a directory of the machine it was made on
    import subprocess

    listed = subprocess.run(["git", "grep", "-l", str(REPO_ROOT.parent) + "/", "--", "benchmarks/results"],
                            capture_output=True, text=True, cwd=REPO_ROOT)
    assert listed.stdout == "", listed.stdout[:1000]
