""".ci/run runs README's install and test command, then ruff, mypy and lint-imports, and fails if any fails.

The script runs in a scratch copy whose tools are stubs: a fake ``python3`` makes a ``.venv`` whose activate
script puts stub ``pip``, ``pytest``, ``ruff``, ``mypy`` and ``lint-imports`` first on PATH; each stub logs its
command line and exits with the code the test asks for.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

CI_SCRIPT = Path(__file__).resolve().parents[2] / ".ci" / "run"
TOOLS = ("pip", "pytest", "ruff", "mypy", "lint-imports")

STUB = """#!/usr/bin/env bash
echo "$(basename "$0") $*" >> "$CI_LOG"
exit "${{CI_EXIT_{var}:-0}}"
"""

FAKE_PYTHON = """#!/usr/bin/env bash
# "python3 -m venv .venv": a venv whose activate puts the stubs first on PATH
echo "python3 $*" >> "$CI_LOG"
mkdir -p .venv/bin
echo 'export PATH="$CI_STUBS:$PATH"' > .venv/bin/activate
"""


@pytest.fixture
def ci(tmp_path: Path):
    if shutil.which("bash") is None:
        pytest.skip("needs bash")
    repo, stubs = tmp_path / "repo", tmp_path / "stubs"
    (repo / ".ci").mkdir(parents=True)
    shutil.copy(CI_SCRIPT, repo / ".ci" / "run")
    stubs.mkdir()
    for tool in TOOLS:
        (stubs / tool).write_text(STUB.format(var=tool.replace("-", "_").upper()))
        (stubs / tool).chmod(0o755)
    (stubs / "python3").write_text(FAKE_PYTHON)
    (stubs / "python3").chmod(0o755)
    log = tmp_path / "log"

    def run(**exit_codes: int) -> tuple[int, list[str], str]:
        env = {k: v for k, v in os.environ.items() if k != "VIRTUAL_ENV"}
        env.update(CI_LOG=str(log), CI_STUBS=str(stubs), PATH=f"{stubs}:{env.get('PATH', '')}")
        env.update({f"CI_EXIT_{k.upper()}": str(v) for k, v in exit_codes.items()})
        log.write_text("")
        p = subprocess.run(["bash", str(repo / ".ci" / "run")], env=env, capture_output=True, text=True,
                           timeout=60)
        return p.returncode, [line.rstrip() for line in log.read_text().splitlines()], p.stderr

    return run


def test_all_checks_run_in_order_and_pass(ci) -> None:
    code, log, _ = ci()
    assert code == 0
    assert log == [
        "python3 -m venv .venv",
        "pip install -e .[test]",
        "pytest",
        "ruff check .",
        "mypy sim guidance planner",
        "lint-imports",
    ]


@pytest.mark.parametrize(
    ("tool", "exit_code"),
    [("pytest", 1), ("pytest", 5), ("ruff", 1), ("mypy", 1), ("lint_imports", 1)],
)
def test_any_failing_check_fails_the_run_and_the_others_still_run(ci, tool: str, exit_code: int) -> None:
    code, log, err = ci(**{tool: exit_code})
    assert code == 1
    assert len(log) == 6  # every check ran
    assert "CI failed:" in err and tool.replace("_", "-") in err


def test_a_failed_install_stops_before_the_checks(ci) -> None:
    code, log, _ = ci(pip=1)
    assert code != 0
    assert log == ["python3 -m venv .venv", "pip install -e .[test]"]
