"""The documentation: the Sphinx site builds with warnings as errors (a broken docstring fails here), its API
pages list what a user looks for, and the README keeps its shape."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_the_site_builds_without_warnings_and_the_gailsac_page_lists_expert_demos(tmp_path):
    out = tmp_path / "html"
    res = subprocess.run([sys.executable, "-m", "sphinx", "-b", "html", "-W", "--keep-going", "-q", str(ROOT / "docs"),
                          str(out)], capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert res.returncode == 0, res.stderr[-5000:]
    gailsac = (out / "api" / "gailsac.html").read_text()
    assert "expert_demos" in gailsac and "sb3_gasil.algorithms.gail_sac.GAILSAC" in gailsac
    for page in ("install", "main_job", "quickstart", "methods", "demos", "maniskill_tasks", "experiments",
                 "checkpoints", "faults", "vulkan", "results/benchmarks", "results/paper_regime", "results/sapien", "results/four_tasks",
                 "api/experiments", "api/data", "api/envs", "api/common"):
        assert (out / f"{page}.html").is_file(), page
    assert "ExperimentConfig" in (out / "api" / "experiments.html").read_text()
    assert "load_demos" in (out / "api" / "data.html").read_text()


def test_readme_is_short_and_opens_with_the_three_commands():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 300, len(lines)
    head = "\n".join(lines[:25])
    for command in ("make install", "make train", "make test"):
        assert command in head, command
    # CI runs exactly the README's install and test commands
    ci = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()
          if line.strip() and not line.startswith("#") and not line.startswith(("set ", "cd "))]
    assert ci == ["make install", "make test"]
