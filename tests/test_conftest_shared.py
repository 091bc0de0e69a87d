"""The shared data fixture: missing data is a loud skip, and a failure under ``CI=true``."""

from __future__ import annotations

from pathlib import Path

NEEDS_SHARED = """
def test_needs_the_logs(shared_dir):
    assert (shared_dir / "data").is_dir()
"""


def _session(pytester, monkeypatch, ci: str | None):
    # the project's conftest, in a folder with no shared/ beside it
    pytester.makeconftest(Path(__file__).with_name("conftest.py").read_text())
    pytester.makepyfile(test_shared=NEEDS_SHARED)
    if ci is None:
        monkeypatch.delenv("CI", raising=False)
    else:
        monkeypatch.setenv("CI", ci)
    return pytester.runpytest_subprocess("-p", "no:cacheprovider", "-rs")


def test_missing_shared_data_is_a_loud_skip(pytester, monkeypatch):
    res = _session(pytester, monkeypatch, None)
    res.assert_outcomes(skipped=1)
    res.stdout.fnmatch_lines(["*1 tests did NOT run: shared data folder missing*",
                              "SKIPPED*shared data folder missing: this test needs the real*"])


def test_missing_shared_data_fails_in_ci(pytester, monkeypatch):
    res = _session(pytester, monkeypatch, "true")
    res.assert_outcomes(errors=1)
    res.stdout.fnmatch_lines(["*shared data folder missing*CI=true, so this is a failure*"])
