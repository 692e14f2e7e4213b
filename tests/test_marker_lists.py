"""The root conftest.py's check of the marker lists, on a suite of its own (pytester)."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest_plugins = ("pytester",)

ROOT_CONFTEST = Path(__file__).resolve().parents[1] / "conftest.py"


@pytest.fixture
def suite(pytester: pytest.Pytester) -> pytest.Pytester:
    """The root conftest, and a folder whose conftest lists one test that exists."""
    pytester.makeconftest(ROOT_CONFTEST.read_text())
    folder = pytester.mkdir("unit")
    (folder / "test_a.py").write_text("def test_here():\n    pass\n\n"
                                      "def test_other():\n    pass\n")
    return pytester


def lists(pytester: pytest.Pytester, entries: dict[str, str]) -> None:
    (pytester.path / "unit" / "conftest.py").write_text(f"MARKER_LISTS = {{'SLOW': {entries!r}}}\n")


def test_lists_naming_collected_tests_pass(suite: pytest.Pytester) -> None:
    lists(suite, {"test_a.py::test_here": "why", "test_a.py": "the module"})
    suite.runpytest("--collect-only", "-q").assert_outcomes()
    assert suite.runpytest("-q").ret == 0


def test_an_entry_naming_no_test_stops_the_run_and_says_which(suite: pytest.Pytester) -> None:
    lists(suite, {"test_a.py::test_here": "why", "test_a.py::test_renamed": "why"})
    result = suite.runpytest("-q")
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    result.stderr.fnmatch_lines(["*unit/conftest.py: these entries name no test*"
                                 "SLOW: test_a.py::test_renamed*"])
    assert "test_here" not in result.stderr.str()


def test_a_module_picked_by_node_id_is_not_checked(suite: pytest.Pytester) -> None:
    lists(suite, {"test_a.py::test_renamed": "why"})
    assert suite.runpytest("-q", "unit/test_a.py::test_other").ret == 0


def test_an_entry_naming_no_file_stops_any_run(suite: pytest.Pytester) -> None:
    lists(suite, {"test_gone.py": "renamed to test_a.py"})
    result = suite.runpytest("-q", "unit/test_a.py::test_other")
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    result.stderr.fnmatch_lines(["*SLOW: test_gone.py*"])
