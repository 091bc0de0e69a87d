"""The manual: the module map against the packages, the README's shape, the MkDocs build, and
the benchmark scripts' command lines."""

from __future__ import annotations

import importlib
import os
import pkgutil
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
ARCHITECTURE = REPO / "docs" / "architecture.md"
README = REPO / "README.md"
PACKAGES = ("tiltquad_px4", "sitl_bridge")
BENCHMARKS = sorted((REPO / "benchmarks").glob("bench_*.py"))

#: the first two fenced blocks of the README: install and run the demo; install and test
DEMO_COMMAND = ("python3 -m venv .venv && . .venv/bin/activate && pip install -e . && "
                "tiltquad-px4 demo")
TEST_COMMAND = ("python3 -m venv .venv && . .venv/bin/activate && pip install -e '.[test]' && "
                "python -m pytest")


def package_modules() -> set[str]:
    """Every module and package of the two packages, by dotted name (pkgutil's walk)."""
    names: set[str] = set()
    for top in PACKAGES:
        pkg = importlib.import_module(top)
        names.add(top)
        for info in pkgutil.walk_packages(pkg.__path__, prefix=f"{top}."):
            names.add(info.name)
    return names


def module_map(text: str) -> list[str]:
    """Dotted names listed as ``- `name`: job`` under the page's "Module map" heading."""
    m = re.search(r"^## Module map\s*$(.*?)(?=^## |\Z)", text, re.M | re.S)
    assert m, f"{ARCHITECTURE}: no '## Module map' section"
    return re.findall(r"^- `([A-Za-z_][\w.]*)`: \S", m.group(1), re.M)


def test_module_map_lists_exactly_the_modules():
    listed = module_map(ARCHITECTURE.read_text(encoding="utf-8"))
    dupes = sorted({n for n in listed if listed.count(n) > 1})
    actual = package_modules()
    missing = sorted(actual - set(listed))
    extra = sorted(set(listed) - actual)
    assert not (missing or extra or dupes), (
        f"{ARCHITECTURE.relative_to(REPO)} module map: missing {missing}, "
        f"not modules {extra}, listed twice {dupes}")


def test_module_map_parser_sees_a_missing_module():
    """The comparison above fails when a module is left out (guards the parser itself)."""
    text = ARCHITECTURE.read_text(encoding="utf-8")
    cut = text.replace("- `tiltquad_px4.sim.metrics`:", "- tiltquad_px4.sim.metrics:")
    assert "tiltquad_px4.sim.metrics" in package_modules()
    assert "tiltquad_px4.sim.metrics" not in module_map(cut)
    assert "tiltquad_px4.sim.metrics" in module_map(text)


def fenced_blocks(text: str) -> list[str]:
    """Contents of the fenced code blocks, in order."""
    return [m.group(1).strip() for m in re.finditer(r"^```[^\n]*\n(.*?)^```", text, re.M | re.S)]


def test_readme_is_short_and_opens_with_the_two_commands():
    text = README.read_text(encoding="utf-8")
    n = len(text.splitlines())
    assert n <= 250, f"README.md has {n} lines (at most 250)"
    blocks = fenced_blocks(text)
    assert blocks[:2] == [DEMO_COMMAND, TEST_COMMAND]


def test_readme_second_block_is_what_ci_runs():
    """.ci/run takes the README's second fenced block with awk; it must be the test command."""
    awk = shutil.which("awk")
    if awk is None:
        pytest.skip("no awk")
    out = subprocess.run([awk, "/^```/{n++; next} n==3{print}", str(README)],
                         capture_output=True, text=True, check=True).stdout.strip()
    assert out == TEST_COMMAND
    assert "awk '/^```/{n++; next} n==3{print}' README.md" in (REPO / ".ci" / "run").read_text()


def test_readme_links_into_docs_resolve():
    text = README.read_text(encoding="utf-8")
    links = re.findall(r"\]\((docs/[^)#]+)\)", text)
    assert links, "README.md links to no page of docs/"
    missing = [p for p in links if not (REPO / p).is_file()]
    assert not missing, f"README.md links to missing pages: {missing}"


def test_mkdocs_build_strict(tmp_path):
    pytest.importorskip("mkdocs")
    pytest.importorskip("mkdocstrings_handlers.python")
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir",
                        str(tmp_path / "site")], cwd=REPO, capture_output=True, text=True,
                       timeout=600, env=env)
    warnings = [ln for ln in r.stderr.splitlines() if "WARNING" in ln or "ERROR" in ln]
    assert r.returncode == 0, "\n".join(warnings) or r.stderr[-2000:]
    html = (tmp_path / "site" / "architecture" / "index.html").read_text(encoding="utf-8")
    assert "tiltquad_px4.sim.metrics" in html
    api = (tmp_path / "site" / "api" / "model" / "index.html").read_text(encoding="utf-8")
    assert "load_vehicle" in api, "the API page holds no docstring of tiltquad_px4.model"
    perf = (tmp_path / "site" / "performance" / "index.html").read_text(encoding="utf-8")
    assert "<!-- results:" not in perf
    for script in BENCHMARKS:
        assert f"benchmarks/results/{script.stem}.json" in perf


def test_there_are_benchmarks():
    assert {p.stem for p in BENCHMARKS} >= {"bench_plant", "bench_closed_loop",
                                            "bench_log_report", "bench_bridge"}


@pytest.mark.parametrize("script", BENCHMARKS, ids=lambda p: p.stem)
def test_benchmark_answers_help(script):
    r = subprocess.run([sys.executable, str(script), "--help"], cwd=REPO, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.startswith("usage:") and "--results" in r.stdout


@pytest.mark.parametrize("script", BENCHMARKS, ids=lambda p: p.stem)
def test_benchmark_results_file_is_committed_and_quoted(script):
    """Each benchmark's results file holds its figures, targets and machine, and the
    Performance page quotes it (the build fills the table from the file)."""
    import json

    path = REPO / "benchmarks" / "results" / f"{script.stem}.json"
    doc = json.loads(path.read_text(encoding="utf-8"))
    assert doc["benchmark"] == script.stem
    assert {"node", "processor", "cpu_count", "python", "numpy"} <= set(doc["machine"])
    assert doc["figures"] and doc["targets"]
    for t in doc["targets"]:
        assert t["figure"] in doc["figures"], f"{path.name}: target on a missing figure"
        assert t["passed"] == (t["value"] >= t["limit"] if t["op"] == ">="
                               else t["value"] <= t["limit"])
    assert doc["passed"] == all(t["passed"] for t in doc["targets"])
    page = (REPO / "docs" / "performance.md").read_text(encoding="utf-8")
    assert f"<!-- results: {script.stem} -->" in page
